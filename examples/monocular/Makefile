# One camera, no keypoints (4D-Animal): the template fitted to one camera's masks, dense
# pixel-to-vertex correspondences (a CSE model's, here synth's) and point tracks (CoTracker's
# layout), then scored in the cameras it never saw. Run `make` in a project folder
# (PRESET=tiny|small|fly-around|pig-fly-around, CAMERA=cam1, SEED=N; pig-fly-around: 200 frames of
# the PIG, about a quarter of an hour). With your own video: put your masks in raw/masks/,
# your frames in raw/frames/, a calibration with one camera, your CSE maps and tracks, and
# start at masks.h5.
ANIMRECON ?= animrecon
PRESET    ?= tiny
CAMERA    ?= cam1
SEED      ?= 0

all: reports/metrics.json
	@echo "look at reports/fit_overlay_*.png and reports/fit_losses.png:"
	@ls reports/fit_overlay_*.png

synth.json:
	$(ANIMRECON) synth $(PRESET) --out . --seed $(SEED)

# a still rig's calibration.toml, or (PRESET=fly-around, pig-fly-around) each moving camera's pose per frame
cameras.h5: synth.json
	$(ANIMRECON) import-calibration $(if $(wildcard raw/cameras),raw/cameras,raw/calibration.toml)

masks.h5: cameras.h5
	$(ANIMRECON) segment-import

correspondences.h5: masks.h5
	$(ANIMRECON) import-correspondences raw/cse/$(CAMERA).npz --camera $(CAMERA)

tracks.h5: masks.h5
	$(ANIMRECON) import-tracks raw/tracks/$(CAMERA).npz --camera $(CAMERA)

fit.h5: correspondences.h5 tracks.h5
	$(ANIMRECON) fit --monocular --camera $(CAMERA)

# fit_masks.h5 holds the fit's silhouettes in every camera: the others are novel views
reports/metrics.json: fit.h5
	$(ANIMRECON) evaluate fit_masks.h5 masks.h5

clean:
	rm -rf *.h5 *.toml *.trc *.ply *.json *.yaml raw truth meshes reports .*.stage.json

.PHONY: all clean
