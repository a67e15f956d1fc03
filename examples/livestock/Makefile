# Livestock body measurement from depth cameras, on synthetic data with ground truth (the PIG
# model as the animal, seen by three Kinect-like depth cameras in a passage):
#   depth views -> clean-cloud -> scan-keypoints -> fit --points -> measure -> evaluate
# and a statistical shape model of the synthetic population (build-ssm), then the same fit
# with it. Copy this file into an empty folder (`animrecon init DIR`) and run
# `make`. One folder per animal: the folder's name is its subject.
ANIMRECON ?= animrecon
# the PIG model shipped with animrecon (or a folder of its files)
PIG       ?= pig
SEED      ?= 2

all: reports/metrics.json reports/metrics_ssm.json

# three depth views (16-bit PNG + intrinsics, and the same as PLY clouds), DeepLabCut landmarks
# on each, the truth, and a shape / pose population of registered meshes
truth/measurements.csv:
	$(ANIMRECON) synth pig --out . --model $(PIG) --seed $(SEED)

cloud.ply: truth/measurements.csv
	$(ANIMRECON) clean-cloud raw/depth_png

scan_keypoints.h5: truth/measurements.csv
	$(ANIMRECON) scan-keypoints raw/dlc_depth --depth raw/depth_png

fit.h5: cloud.ply scan_keypoints.h5
	$(ANIMRECON) fit --points cloud.ply --keypoints scan_keypoints.h5

measurements.h5: fit.h5
	$(ANIMRECON) measure fit.h5

# MAE and MAPE against the "manual" measurements; reports/measurements_mape.png
reports/metrics.json: measurements.h5
	$(ANIMRECON) evaluate measurements.h5 truth/measurements.csv --out $@

# PCA shape model, pose prior and SSDR weights; reports/build_ssm.png
ssm.h5: truth/measurements.csv
	$(ANIMRECON) build-ssm raw/population/shapes --poses truth/population_pose.h5

fit_ssm.h5: cloud.ply scan_keypoints.h5 ssm.h5
	$(ANIMRECON) fit --points cloud.ply --keypoints scan_keypoints.h5 --ssm ssm.h5 --out $@

measurements_ssm.h5: fit_ssm.h5
	$(ANIMRECON) measure fit_ssm.h5 --out $@

reports/metrics_ssm.json: measurements_ssm.h5
	$(ANIMRECON) evaluate measurements_ssm.h5 truth/measurements.csv --out $@
