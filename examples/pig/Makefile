# Example pipeline on the real PIG model. Copy this file and angles.yaml into a project
# folder (`animrecon init DIR`), then run `make`.
ANIMRECON ?= animrecon
# the PIG model shipped with animrecon (or a folder of its files)
PIG       ?= pig
FRAMES    ?= 24

all: inspect reports/metrics.json built.h5

template.h5: animrecon.yaml
	$(ANIMRECON) import-template $(PIG) --out $@

pose.h5: template.h5 angles.yaml
	$(ANIMRECON) pose template.h5 --angles angles.yaml --frames $(FRAMES) --out $@

# a perturbed copy: the same keyframes with 3 degrees of joint-angle noise
pose_perturbed.h5: template.h5 angles.yaml
	$(ANIMRECON) pose template.h5 --angles angles.yaml --frames $(FRAMES) --random-deg 3 --seed 1 --out $@

inspect: template.h5 pose.h5
	$(ANIMRECON) inspect template.h5
	$(ANIMRECON) inspect pose.h5
	$(ANIMRECON) inspect meshes/pose/frame_0012.ply

reports/metrics.json: pose_perturbed.h5 pose.h5
	$(ANIMRECON) evaluate pose_perturbed.h5 pose.h5 --pck 0.02 --out $@

# the PIG mesh re-rigged by build-template from its own joints (heat-diffusion weights;
# reports/built_*.png); the published mesh has a few small holes, closed first
built.h5: template.h5
	$(ANIMRECON) export-skeleton template.h5 -o skeleton.yaml
	$(ANIMRECON) build-template template.ply --from-mesh --fill-holes -s skeleton.yaml -o $@

.PHONY: all inspect
