# Two commands do all the set-up: `make run` and `make test`. Everything else is optional.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
TORCH_VERSION := 2.14.1
TORCHVISION_VERSION := 0.29.1
STAMP_RUN := $(VENV)/.installed-run
STAMP_DEV := $(VENV)/.installed-dev
RUN_ARGS ?=

.PHONY: run test install install-dev system-deps lint bench results studies clean

run: install system-deps
	$(VENV)/bin/fsnet up $(RUN_ARGS)

test: install-dev system-deps
	$(PY) -m pytest $(PYTEST_ARGS)

install: $(STAMP_RUN)
install-dev: $(STAMP_DEV)

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# torch and torchvision first, pinned as a matching pair: torchvision's operators (NMS) are built
# against one torch release, and an unpinned pair pulled in by another package would download
# several GB. The development machines hold this pair on local disk (a CUDA build that also runs
# on the CPU); torchvision builds for the CPU-only torch wheel are not published on PyPI.
$(STAMP_RUN): pyproject.toml setup.py Makefile | $(PY)
	$(PIP) install --quiet torch==$(TORCH_VERSION) torchvision==$(TORCHVISION_VERSION)
	$(PIP) install --quiet -e .
	touch $@

$(STAMP_DEV): pyproject.toml setup.py $(STAMP_RUN)
	$(PIP) install --quiet -e '.[dev,export]'
	touch $@

# Mesa EGL for headless rendering (pyrender through EGL on the CPU), installed only when missing.
EGL_PACKAGES := libegl1 libgl1 libgl1-mesa-dri libegl-mesa0
system-deps:
	@missing=""; for p in $(EGL_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

lint: install-dev
	$(VENV)/bin/ruff check shared services tools tests

# The fixed test split and its robustness variants (same scenes; noise off; a farther camera), then
# `fsnet eval` of the shipped default model on each, then docs/results.md.
FSNET := $(VENV)/bin/fsnet
TEST_RECIPE := --split test --scenes 60 --frames-per-scene 2 --seed 1000
# A second, larger split of unseen instances: how far the detector's test-split AP carries (docs/detection.md).
DETECTOR_VAL_RECIPE := --split test --scenes 200 --frames-per-scene 2 --seed 2000
# Shapes from outside the procedural families, rendered as user meshes (tools/off_family_meshes.py).
MESHES_RECIPE := --split test --meshes data/off-family-meshes --mesh-units m --scenes 40 --frames-per-scene 2 --seed 1000 --min-objects 3
results: install system-deps
	$(FSNET) dataset --out data/test $(TEST_RECIPE)
	$(FSNET) dataset --out data/test-clean $(TEST_RECIPE) --no-depth-noise
	$(FSNET) dataset --out data/test-far $(TEST_RECIPE) --min-distance-m 1.2 --max-distance-m 2.0
	$(FSNET) dataset --out data/test-resting $(TEST_RECIPE) --stable-pose-probability 0.5 --touching-probability 0.5
	$(FSNET) eval --checkpoint default --data data/test --out out/results/gt
	$(FSNET) eval --checkpoint default --data data/test --boxes jitter --out out/results/jitter
	$(FSNET) eval --checkpoint default --data data/test-clean --out out/results/clean
	$(FSNET) eval --checkpoint default --data data/test-far --out out/results/far
	$(FSNET) eval --checkpoint default --data data/test-resting --out out/results/resting
	$(FSNET) eval --checkpoint default --data data/test --boxes detector --detector default --out out/results/detector
	$(FSNET) dataset --out data/val-detector $(DETECTOR_VAL_RECIPE)
	$(FSNET) eval --checkpoint default --data data/val-detector --boxes detector --detector default --out out/results/val-detector
	$(PY) -m fsnet.tools.off_family_meshes data/off-family-meshes
	$(FSNET) dataset --out data/test-meshes $(MESHES_RECIPE)
	$(FSNET) eval --checkpoint default --data data/test-meshes --out out/results/meshes
	$(FSNET) eval --checkpoint default --data data/test-meshes --boxes detector --detector default --out out/results/meshes-detector
	$(PY) -m fsnet.tools.results_doc out/results docs/results.md models/default/TRAINING.md docs/studies

# The paper's studies under the `small` budget (hours on a 2-core CPU; each command resumes where it
# stopped), published to docs/studies/ and into docs/results.md (docs/experiments.md).
TRAIN_RECIPE := --split train --scenes 600 --frames-per-scene 5 --seed 1
VAL_RECIPE := --split test --scenes 30 --frames-per-scene 2 --seed 2000
studies: install system-deps
	$(FSNET) dataset --out data/train $(TRAIN_RECIPE)
	$(FSNET) dataset --out data/val $(VAL_RECIPE)
	$(FSNET) dataset --out data/test $(TEST_RECIPE)
	$(FSNET) experiment ablation --budget small
	$(FSNET) experiment fvr-search --budget small
	$(FSNET) experiment rotations --budget small --tuned runs/experiments/fvr-search-small
	$(FSNET) experiment data-size --budget small
	$(PY) -m fsnet.tools.experiments.publish runs/experiments small docs/studies
	@if [ -f out/results/gt/metrics.json ]; then \
	  $(PY) -m fsnet.tools.results_doc out/results docs/results.md models/default/TRAINING.md docs/studies; \
	else echo "run make results to rebuild docs/results.md with the studies"; fi

bench: install system-deps
	$(VENV)/bin/fsnet bench all

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
