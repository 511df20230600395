# Everything runs inside .venv/, which this Makefile creates and fills.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fpc-installed
BENCH_STAMP := $(VENV)/.fpc-bench-installed
DEMO_OUT ?= demo_out
BENCH_OUT ?= bench_out
REQUIREMENTS := requirements.txt requirements-dev.txt worker-requirements.txt \
	worker-requirements-nodeps.txt pyproject.toml
# The Blender-facing tests (they import bpy), the worker's end to end included;
# `make test-blender BPY=4.2.0` runs them on another bpy release, in its own environment
# .venv-bpy-<release>.
BLENDER_TESTS := tests/extension tests/fpc_addon tests/operators tests/test_strict_layout.py
BPY ?= 4.2.0
BPY_VENV = .venv-bpy-$(BPY)
# The LTS releases `make test` runs the Blender-facing tests on, besides 5.0.
BLENDER_LTS := 4.2.0 4.5.17
# Blender's own extension builder, inside the bpy wheel.
BLENDER_EXT = $(firstword $(wildcard $(VENV)/lib/python3.11/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py))

.PHONY: venv test test-main lts-venvs test-blender test-worker wheels extension demo readme-picture bench lint clean

venv: $(STAMP)

# mediapipe goes in with --no-deps (worker-requirements-nodeps.txt says why).
$(STAMP): $(REQUIREMENTS)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip setuptools wheel
	$(PY) -m pip install -r requirements.txt -r requirements-dev.txt
	$(PY) -m pip install --no-deps -r worker-requirements-nodeps.txt
	$(PY) -m pip install --no-deps --no-build-isolation -e .
	touch $(STAMP)

# The same pins with another bpy (4.2 LTS, 4.5 LTS).
.PRECIOUS: .venv-bpy-%/.fpc-installed
.venv-bpy-%/.fpc-installed: $(REQUIREMENTS)
	$(PYTHON) -m venv .venv-bpy-$*
	.venv-bpy-$*/bin/python -m pip install --upgrade pip setuptools wheel
	.venv-bpy-$*/bin/python -m pip install bpy==$* -r worker-requirements.txt -r requirements-dev.txt
	.venv-bpy-$*/bin/python -m pip install --no-deps -r worker-requirements-nodeps.txt
	.venv-bpy-$*/bin/python -m pip install --no-deps --no-build-isolation -e .
	touch $@

# One after the other, also under make -j: each editable install writes fpc.egg-info into
# the source tree.
$(foreach v,$(wordlist 2,$(words $(BLENDER_LTS)),$(BLENDER_LTS)),.venv-bpy-$(v)/.fpc-installed): \
	| .venv-bpy-$(firstword $(BLENDER_LTS))/.fpc-installed

test-blender: test-blender-$(BPY)

# Every Blender-facing test, the worker's end to end included.
test-blender-%: .venv-bpy-%/.fpc-installed
	OMP_NUM_THREADS=1 .venv-bpy-$*/bin/python -m pytest -q -p no:cacheprovider \
		-m "worker or not worker" $(BLENDER_TESTS)

# What `make test` runs on an LTS release: the Blender-facing tests but the worker's end
# to end (test-worker-%) and the whole captures and trainings (marker `pipeline`), whose
# Blender calls the other tests make too; 5.0 runs them all, and test-blender-% runs them
# all on an LTS release (about 3 minutes more each, which `make test` leaves out to stay
# under 12 minutes on 2 cores).
test-lts-%: .venv-bpy-%/.fpc-installed
	OMP_NUM_THREADS=1 .venv-bpy-$*/bin/python -m pytest -q -p no:cacheprovider \
		-m "not worker and not pipeline" $(BLENDER_TESTS)

# A zip install with Install Worker running a take, an encoder and a solve end to end
# (builds a worker environment with pip: about a minute; its own pytest marker);
# test-worker-4.2.0 on another bpy release.
test-worker: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider -m worker tests/extension/test_worker.py

test-worker-%: .venv-bpy-%/.fpc-installed
	OMP_NUM_THREADS=1 .venv-bpy-$*/bin/python -m pytest -q -p no:cacheprovider -m worker \
		tests/extension/test_worker.py

# The OpenCV wheels the manifest lists, for Blender's own Python (pip download).
wheels: $(STAMP)
	$(PY) tools/extension_wheels.py

# One zip per platform in dist/, built by Blender's own builder.
extension: wheels
	mkdir -p dist
	$(PY) $(BLENDER_EXT) build --split-platforms --source-dir . --output-dir dist

# Two jobs at a time on 2 cores, each started when a core is free: bpy 5.0's suite on one;
# on the other the LTS environments and suites and the worker end to end. Each job's
# output is printed when it ends.
test: $(STAMP)
	@echo "make test: bpy 5.0 suite; beside it bpy $(BLENDER_LTS) and the worker test"
	$(MAKE) --no-print-directory -j2 --output-sync=target test-main \
		$(foreach v,$(BLENDER_LTS),test-lts-$(v)) test-worker

test-main: $(STAMP)
	OMP_NUM_THREADS=2 $(PY) -m pytest -q -p no:cacheprovider tests

# One after the other: each editable install writes fpc.egg-info into the source tree.
lts-venvs: $(STAMP)
	for v in $(BLENDER_LTS); do $(MAKE) --no-print-directory .venv-bpy-$$v/.fpc-installed || exit 1; done

demo: $(STAMP)
	$(VENV)/bin/fpc demo --out $(DEMO_OUT)

# The README's picture: the demo's real recording, actor above rig (demo_out/real/strip.png).
readme-picture: $(STAMP)
	$(VENV)/bin/fpc demo --out $(DEMO_OUT) --stage real
	mkdir -p docs/images
	cp $(DEMO_OUT)/real/strip.png docs/images/demo_strip.png

# The benches' own tools (the real-recording judge) go into the same .venv, only here.
$(BENCH_STAMP): $(STAMP) requirements-bench.txt
	$(PY) -m pip install -r requirements-bench.txt
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(PY) bench/run_all.py --out $(BENCH_OUT)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) .venv-bpy-* dist wheels $(DEMO_OUT) $(BENCH_OUT) *.egg-info
