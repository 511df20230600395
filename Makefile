# Everything runs inside .venv/, which this Makefile creates and fills.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fpc-installed
BENCH_STAMP := $(VENV)/.fpc-bench-installed
DEMO_OUT ?= demo_out
BENCH_OUT ?= bench_out
# The face-mesh landmark model; --no-deps: it asks for the non-headless OpenCV.
MEDIAPIPE := mediapipe==0.10.14

.PHONY: venv test demo bench lint clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip setuptools wheel
	$(PY) -m pip install -r requirements.txt -r requirements-dev.txt
	$(PY) -m pip install --no-deps $(MEDIAPIPE)
	$(PY) -m pip install --no-deps --no-build-isolation -e .
	touch $(STAMP)

test: $(STAMP)
	OMP_NUM_THREADS=2 $(PY) -m pytest -q tests

demo: $(STAMP)
	$(VENV)/bin/fpc demo --out $(DEMO_OUT)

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
	rm -rf $(VENV) $(DEMO_OUT) $(BENCH_OUT) *.egg-info
