# Everything runs inside .venv/, which this Makefile creates and fills.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fpc-installed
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

bench: $(STAMP)
	$(PY) bench/run_all.py --out $(BENCH_OUT)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) $(DEMO_OUT) $(BENCH_OUT) *.egg-info
