# Many projects at once (docs/batch.md): four synthetic bee sessions, each calibrated from its
# own keypoints, triangulated and scored against its truth by `animrecon batch` on a local
# Dask cluster (one folder per worker), then one HTML page over all of them.
# Run `make` in an empty folder (N=8 for more sessions; --cluster slurm on a cluster).
# `make long` splits one longer recording's triangulation into overlapping parts run side by
# side (--chunk-frames) and merges them; `animrecon inspect long/points3d.h5` lists the parts.
ANIMRECON ?= animrecon
N         ?= 4
SESSIONS  := $(shell seq 1 $(N))

all: report.html
	@echo "open report.html (no network needed); batch.json holds every folder's outcome"

bee%/synth.json:
	$(ANIMRECON) -q synth tiny --out bee$* --seed $* --size 320x240 --frames 16

report.html: $(foreach i,$(SESSIONS),bee$(i)/synth.json)
	$(ANIMRECON) batch 'bee*' --stages calibrate,triangulate-bpst,evaluate --report $@

long/synth.json:
	$(ANIMRECON) -q synth tiny --out long --seed 9 --size 320x240 --frames 120

long: long/synth.json
	$(ANIMRECON) batch long --stages calibrate,triangulate-bpst --chunk-frames 40 --chunk-overlap 10 --report long.html
	$(ANIMRECON) inspect long/points3d.h5

.PHONY: all long
