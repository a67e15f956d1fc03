# animrecon: `make demo` sets up and runs the demo, `make test` sets up and runs the tests.
VENV   ?= .venv
PYTHON ?= python3
# Install torch before the package: a bare `torch` requirement can pull a multi-GB CUDA build.
TORCH  ?= torch==2.13.0
# the PIG model: pig, the one shipped with animrecon, or a folder of its files
PIG    ?= pig
PY     := $(VENV)/bin/python
BIN    := $(abspath $(VENV)/bin)

.PHONY: setup test demo demo-full bench clean libusb validator

setup: $(VENV)/.installed libusb validator

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q $(TORCH)
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

# the Khronos glTF validator, for the export tests (skipped, with the reason, where npm is missing)
GLTF_VALIDATOR ?= gltf-validator@2.0.0-dev.3.10
validator:
	@if [ ! -d $(VENV)/node/node_modules/gltf-validator ] && command -v npm >/dev/null; then \
	  npm install --silent --no-audit --no-fund --prefix $(VENV)/node $(GLTF_VALIDATOR) >/dev/null || echo "could not install $(GLTF_VALIDATOR); its test is skipped"; \
	fi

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

# one pytest worker per core, each single-threaded (torch, OpenMP and BLAS): two threads per
# worker on 2 cores ran the suite 12% slower (287 s against 253 s)
test: setup
	$(BIN)/ruff check animrecon tests bench examples
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist loadfile --durations=10

# `make demo`: the quick tour (examples/tour/Makefile, about two minutes on 2 cores): a bee
# calibrated, triangulated, fitted and tracked, and a pig measured from depth cameras, under
# demo/, printing where the pictures are. `make demo-full`: the complete pipelines under
# demo-full/ (examples/bee, pig, livestock and cattle, default schedules; tens of minutes).
demo: setup
	rm -rf demo
	mkdir -p demo
	cp examples/tour/Makefile demo/
	$(MAKE) -j2 -C demo ANIMRECON=$(BIN)/animrecon PIG=$(PIG)

demo-full: setup
	rm -rf demo-full
	for ex in bee pig livestock cattle; do mkdir -p demo-full/$$ex && cp examples/$$ex/* demo-full/$$ex/; done
	$(BIN)/animrecon -q init demo-full/pig
	$(MAKE) -C demo-full/bee ANIMRECON=$(BIN)/animrecon
	$(MAKE) -C demo-full/pig ANIMRECON=$(BIN)/animrecon PIG=$(PIG)
	$(MAKE) -C demo-full/livestock ANIMRECON=$(BIN)/animrecon PIG=$(PIG)
	$(MAKE) -C demo-full/cattle ANIMRECON=$(BIN)/animrecon PIG=$(PIG)

bench: setup
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) bench/bench_lbs.py
	$(PY) bench/bench_triangulate.py
	$(PY) bench/bench_calibrate.py
	$(PY) bench/bench_human.py
	$(PY) bench/bench_render.py
	$(PY) bench/bench_fit.py
	$(PY) bench/bench_build_template.py
	$(PY) bench/bench_livestock.py
	$(PY) bench/bench_cattle.py
	$(PY) bench/bench_track_gs.py
	$(PY) bench/bench_startup.py

clean:
	rm -rf demo demo-full .pytest_cache
