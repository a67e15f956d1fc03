# A synthetic bumblebee recording with ground truth, then the whole BioMTBee pipeline:
# import the masks and frames, calibrate the cameras from the animal's own keypoints,
# triangulate with BPST, fit the template, and score every step against the truth.
# Run `make` in a project folder (PRESET=tiny|small|bee-dbs, SEED=N).
ANIMRECON ?= animrecon
PRESET    ?= small
SEED      ?= 0

all: reports/metrics.json exports
	@echo "look at reports/contact_sheet.png, segment_import.png, calibration.png, triangulation.png,"
	@echo "fit_losses.png, built_skeleton.png, built_weights.png and the fit overlays:"
	@ls reports/fit_overlay_*.png
	@echo "and at the exports: fit.mp4 (any player), fit.glb (Blender, three.js), points3d.c3d, pose-3d.csv"

# inputs as a study brings them (raw/: DeepLabCut keypoints, masks, frames, calibration.toml
# for the intrinsics, a CT scan) and the truth (truth/)
synth.json:
	$(ANIMRECON) synth $(PRESET) --out . --seed $(SEED)
	$(ANIMRECON) inspect truth/pose.h5

masks.h5: synth.json
	$(ANIMRECON) segment-import --pose truth/pose.h5 --cameras truth/cameras.h5

cameras.h5: masks.h5
	$(ANIMRECON) calibrate

points3d.h5: cameras.h5
	$(ANIMRECON) triangulate-bpst

fit.h5: points3d.h5 masks.h5
	$(ANIMRECON) fit

reports/metrics.json: fit.h5 built.h5
	$(ANIMRECON) evaluate

# the results for other tools (docs/export.md): the fit as an animated glTF and an overlay
# video, the 3D keypoints as C3D and in anipose's pose-3d CSV layout
exports: fit.h5
	$(ANIMRECON) export fit.h5 --to fit.glb
	$(ANIMRECON) export fit.h5 --to fit.mp4
	$(ANIMRECON) export points3d.h5 --to points3d.c3d
	$(ANIMRECON) export points3d.h5 --to pose-3d.csv

# the template rebuilt from the CT scan with the true skeleton (reports/built_*.png)
built.h5: synth.json
	$(ANIMRECON) export-skeleton template.h5 -o skeleton.yaml
	$(ANIMRECON) build-template raw/ct/scan.tif -s skeleton.yaml -o built.h5

# joint angles refined from pixels by rigged Gaussian splats, from the fit (GHOST; a few
# minutes on a CPU: `make track`; reports/track_*.png, track.mot)
track.h5: fit.h5 masks.h5
	$(ANIMRECON) track-gs --init fit.h5 --max-frames $(TRACK_FRAMES)
	$(ANIMRECON) evaluate track.h5 truth/pose.h5 --out reports/track_metrics.json

TRACK_FRAMES ?= 10
track: track.h5

.PHONY: all track exports
