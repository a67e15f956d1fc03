# animrecon: `make demo` sets up and runs the demo, `make test` sets up and runs the tests.
VENV   ?= .venv
PYTHON ?= python3
# Install torch before the package: a bare `torch` requirement can pull a multi-GB CUDA build.
TORCH  ?= torch==2.13.0
PIG    ?= $(abspath ../shared/data/pig_model)
PY     := $(VENV)/bin/python
BIN    := $(abspath $(VENV)/bin)

.PHONY: setup test demo bench clean libusb

setup: $(VENV)/.installed libusb

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q $(TORCH)
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

# open3d needs the system library libusb-1.0
libusb:
	@if ! /sbin/ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0 (needed by open3d)"; \
	    apt-get install -y -q libusb-1.0-0 >/dev/null || { apt-get update -q >/dev/null && apt-get install -y -q libusb-1.0-0 >/dev/null; }; \
	  else \
	    echo "open3d needs libusb-1.0: run  sudo apt-get install -y libusb-1.0-0"; exit 1; \
	  fi; \
	fi

test: setup
	$(PY) -m pytest -q

# The example pipelines in fresh project folders under demo/:
#  demo/bee: `animrecon synth small`, a synthetic bumblebee recording with ground truth;
#  demo/pig: import the real PIG template, pose it, write and inspect the artifacts, and
#            evaluate a perturbed copy against the original;
#  demo/livestock: body measurements from synthetic depth views of the PIG (clean-cloud,
#            scan-keypoints, fit --points, measure, evaluate) and a shape model (build-ssm).
demo: setup
	rm -rf demo
	mkdir -p demo/bee
	cp examples/bee/Makefile demo/bee/
	$(MAKE) -C demo/bee ANIMRECON=$(BIN)/animrecon
	$(BIN)/animrecon init demo/pig
	cp examples/pig/Makefile examples/pig/angles.yaml demo/pig/
	$(MAKE) -C demo/pig ANIMRECON=$(BIN)/animrecon PIG=$(PIG)
	mkdir -p demo/livestock
	cp examples/livestock/Makefile demo/livestock/
	$(MAKE) -C demo/livestock ANIMRECON=$(BIN)/animrecon PIG=$(PIG)

bench: setup
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) bench/bench_lbs.py
	$(PY) bench/bench_triangulate.py
	$(PY) bench/bench_calibrate.py
	$(PY) bench/bench_human.py
	$(PY) bench/bench_render.py
	$(PY) bench/bench_fit.py
	$(PY) bench/bench_build_template.py
	$(PY) bench/bench_livestock.py --pig $(PIG)
	$(PY) bench/bench_cattle.py --pig $(PIG)
	$(PY) bench/bench_track_gs.py
	$(PY) bench/bench_startup.py

clean:
	rm -rf demo .pytest_cache
