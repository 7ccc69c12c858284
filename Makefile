# dwskin — every target installs what it needs into .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
NODE_STAMP := node_modules/.installed

.PHONY: demo test samples bench clean install validator

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

$(NODE_STAMP): package.json
	npm install --no-audit --no-fund --silent
	touch $(NODE_STAMP)

install: $(STAMP)

validator: $(NODE_STAMP)

## demo: bake and compare the bundled arm sample under a 180° twist; prints where the results are
demo: $(STAMP)
	$(PY) -m dwskin.demo

## test: the whole suite (installs .venv and the Khronos glTF-Validator first)
test: $(STAMP) $(NODE_STAMP)
	$(PY) -m pytest -q

## samples: regenerate samples/arm.glb and samples/leg.glb
samples: $(STAMP)
	$(PY) samples/make_samples.py

## bench: speed and memory, as ratios measured side by side in one run
bench: $(STAMP)
	$(PY) -m dwskin.bench

## clean: remove the venv, node_modules and generated outputs
clean:
	rm -rf $(VENV) node_modules build *.egg-info .pytest_cache out bench-out
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
