# Synthetic bumblebee recording with ground truth, in this project folder: six kinds of input
# a real study brings (DeepLabCut keypoints, SAM-style masks, RGB frames, a calibration.toml,
# a micro-CT scan) and the truth to score every later stage against.
# Run `make` here (PRESET=tiny|small|bee-dbs, SEED=N).
ANIMRECON ?= animrecon
PRESET    ?= small
SEED      ?= 0

all: synth.json
	$(ANIMRECON) inspect truth/pose.h5
	$(ANIMRECON) inspect truth/cameras.h5
	@echo "look at reports/contact_sheet.png: every view at frame 0 with keypoints and silhouettes"

synth.json:
	$(ANIMRECON) synth $(PRESET) --out . --seed $(SEED)

.PHONY: all
