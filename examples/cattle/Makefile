# A cow as a Kinect v2 rig records it (synth cattle), measured from the raw files as they come:
# 512x424 depth PNGs with side-to-top text-matrix poses, DeepLabCut keypoints on the
# 1920x1080 colour images under a cattle project's names (mapped to the PIG's landmarks in
# animrecon.yaml). Run `make` in an empty folder (SEED=N).
ANIMRECON ?= animrecon
# the PIG model shipped with animrecon (or a folder of its files)
PIG       ?= pig
SEED      ?= 0

all: reports/metrics.json
	@echo "look at reports/clean_cloud.png, reports/fit_points.png and reports/measurements_mape.png;"
	@echo "reports/measurements.json lists what measure flagged"

synth.json:
	$(ANIMRECON) synth cattle --out . --seed $(SEED) --model $(PIG)

# the views registered into one cloud of the cow (poses from raw/depth_png/*.txt)
cloud.ply: synth.json
	$(ANIMRECON) clean-cloud raw/depth_png

# colour-image keypoints lifted through the depth registered to each colour camera
scan_keypoints.h5: cloud.ply
	$(ANIMRECON) scan-keypoints raw/dlc_color --depth raw/depth_png

fit.h5: scan_keypoints.h5
	$(ANIMRECON) fit --points cloud.ply

measurements.h5: fit.h5
	$(ANIMRECON) measure fit.h5

reports/metrics.json: measurements.h5
	$(ANIMRECON) evaluate measurements.h5 truth/measurements.csv

.PHONY: all
