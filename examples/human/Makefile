# A human-scale capture as real recordings come (synth human): 4 portrait cameras at
# 1088x1920, OpenPose BODY_25B detections with heavy-tailed noise, limb swaps, long
# occlusions and a bystander. Calibrate the cameras from the keypoints alone, triangulate
# with BPST, and score both: against the truth, and by leave-one-camera-out reprojection,
# which needs no truth (what to run on your own recording).
# Run `make` in an empty folder (SEED=N, FRAMES=N).
ANIMRECON ?= animrecon
SEED      ?= 0
FRAMES    ?= 600

all: reports/metrics.json reports/loo.json
	@echo "look at reports/calibration.png (cameras and their errors), triangulation.png and"
	@echo "reports/contact_sheet.png; reports/loo.json scores plain DLT and BPST without the truth"

# inputs as a study brings them: raw/openpose/camXX_json/ (one folder per camera, every
# person detected) and raw/calibration.toml (Pose2Sim's names and metres; its intrinsics used)
synth.json:
	$(ANIMRECON) synth human --out . --seed $(SEED) --frames $(FRAMES)

# the person the cameras agree on, in every camera (the bystander left out)
keypoints2d.h5: synth.json
	$(ANIMRECON) import-keypoints raw/openpose --skeleton body25b

# extrinsics from the keypoints, metric from a shank length (set by synth in animrecon.yaml);
# fails with a one-line reason rather than report a wrong calibration
cameras.h5: keypoints2d.h5
	$(ANIMRECON) calibrate

points3d.h5: cameras.h5
	$(ANIMRECON) triangulate-bpst

reports/metrics.json: points3d.h5
	$(ANIMRECON) evaluate cameras.h5 truth/cameras.h5 --out reports/cameras.json
	$(ANIMRECON) evaluate points3d.h5 truth/keypoints3d.h5

reports/loo.json: cameras.h5
	$(ANIMRECON) evaluate cameras.h5 keypoints2d.h5 --out reports/loo.json

.PHONY: all
