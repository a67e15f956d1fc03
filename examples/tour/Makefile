# The quick tour (`make demo`): animrecon's pipelines once each, on synthetic data with ground
# truth, small enough to watch (about two minutes on 2 cores with `make -j2`). The complete
# pipelines, with the default schedules, are examples/*/Makefile (`make demo-full`).
#   bee/        a bumblebee walking before 3 cameras (320x240, 16 frames): calibration from its
#               own keypoints, BPST triangulation, a short template fit, joint angles from
#               pixels (track-gs), every step scored against the truth
#   livestock/  a pig in a passage seen by three depth cameras: one clean cloud, the PIG fitted
#               to it, body measurements against the truth
# Run `make -j2` in an empty folder.
ANIMRECON ?= animrecon
PIG       ?= pig
SEED      ?= 0
# short schedules for a first look (a fit of 6 frames, 5 tracked): `--set` overrides
# animrecon.yaml for one command
QUICK_FIT   = --set fit.stage1_frames=2 --set fit.stage1_kp_iters=100 --set fit.stage1_iters=25 \
              --set fit.stage2_kp_iters=30 --set fit.stage2_iters=12 --set fit.write_meshes=false
QUICK_TRACK = --set track_gs.gaussians=1200 --set track_gs.ref_iters=80 --set track_gs.track_iters=25

all: bee/reports/track_angles.png livestock/reports/metrics.json
	@echo
	@echo "The pictures:"
	@echo "  bee/reports/calibration.png        cameras from the bee's own keypoints, and their quality gate"
	@echo "  bee/reports/triangulation.png      BPST: reprojection error per keypoint, trajectories"
	@echo "  bee/reports/fit_overlay_*.png      the fitted mesh's outline over the masks and frames"
	@echo "  bee/reports/track_angles.png       joint angles tracked from pixels by rigged Gaussian splats"
	@echo "  bee/fit.mp4, bee/fit.glb           the fit over the footage (any player); animated, for Blender or three.js"
	@echo "  livestock/reports/fit_points.png   the PIG fitted to the depth cloud"
	@echo "  livestock/reports/measurements_mape.png  body measurements against the truth"
	@echo "and the figures: bee/reports/metrics.json, livestock/measurements.csv"

bee/synth.json:
	$(ANIMRECON) synth tiny --out bee --size 320x240 --frames 16 --seed $(SEED)

bee/masks.h5: bee/synth.json
	cd bee && $(ANIMRECON) -q segment-import

bee/cameras.h5: bee/masks.h5
	cd bee && $(ANIMRECON) calibrate

bee/points3d.h5: bee/cameras.h5
	cd bee && $(ANIMRECON) triangulate-bpst

bee/fit.h5: bee/points3d.h5
	cd bee && $(ANIMRECON) $(QUICK_FIT) fit --max-frames 6

bee/reports/metrics.json: bee/fit.h5
	cd bee && $(ANIMRECON) evaluate
	cd bee && $(ANIMRECON) -q export fit.h5 --to fit.mp4
	cd bee && $(ANIMRECON) -q export fit.h5 --to fit.glb

bee/reports/track_angles.png: bee/reports/metrics.json
	cd bee && $(ANIMRECON) $(QUICK_TRACK) track-gs --init fit.h5 --max-frames 5

livestock/truth/measurements.csv:
	$(ANIMRECON) synth pig --out livestock --model $(PIG) --population 2 --seed $(SEED)

livestock/fit.h5: livestock/truth/measurements.csv
	cd livestock && $(ANIMRECON) clean-cloud raw/depth_png
	cd livestock && $(ANIMRECON) scan-keypoints raw/dlc_depth --depth raw/depth_png
	cd livestock && $(ANIMRECON) fit --points cloud.ply

livestock/reports/metrics.json: livestock/fit.h5
	cd livestock && $(ANIMRECON) measure fit.h5
	cd livestock && $(ANIMRECON) evaluate measurements.h5 truth/measurements.csv

.PHONY: all
