# dwskin — every target installs what it needs into .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
KERNELS_STAMP := $(VENV)/.kernels
#: what the kernels compiled ahead of time follow from (dwskin/aot.py's fingerprint, and the build)
KERNEL_SOURCES := dwskin/_kernels.py dwskin/metrics/_kernels.py dwskin/gltf/_kernels.py dwskin/_weld_kernels.py \
	dwskin/aot_threading.c dwskin/aot_build.py dwskin/aot.py dwskin/kernel_layout.py
NODE_STAMP := node_modules/.installed

.PHONY: demo test fuzz samples bench clean install validator

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@# dwskin's bytecode now: an editable install writes none, and where PYTHONDONTWRITEBYTECODE is
	@# set every command would compile the package from source (~0.3 s); stale files are ignored
	$(PY) -m compileall -q dwskin
	touch $(STAMP)

$(KERNELS_STAMP): $(STAMP) $(KERNEL_SOURCES)
	@# numba compiles dwskin's kernels into its cache, then the same kernels into an extension
	@# module a command loads without numba (dwskin/aot.py); not silently on the first command
	$(PY) -m dwskin.aot_build samples/arm.glb
	touch $(KERNELS_STAMP)

$(NODE_STAMP): package.json
	npm install --no-audit --no-fund --silent
	touch $(NODE_STAMP)

install: $(STAMP) $(KERNELS_STAMP)

validator: $(NODE_STAMP)

## demo: bake and compare the bundled arm sample under a 180° twist; prints where the results are
demo: $(STAMP) $(KERNELS_STAMP)
	@mkdir -p out
	$(PY) -m dwskin weights samples/arm.glb -o out/arm.dw.glb --force
	$(PY) -m dwskin bake out/arm.dw.glb --clip twist180 --method lbs,dw,dw-blend,dw-twist,dqs -o out/arm.bake --force
	$(PY) -m dwskin compare out/arm.dw.glb --clip twist180 --methods lbs,dw,dw-twist,dqs -o out/arm-twist180.png --force
	@echo
	@echo "results:"
	@echo "  out/arm.dw.glb         the arm with rotation weights and curvature (open it in any glTF viewer)"
	@echo "  out/arm.bake/          per-method frames, baked.glb, positions.npy and manifest.json (metrics)"
	@echo "  out/arm-twist180.png   the before/after comparison sheet"

## test: the whole suite (installs .venv and the Khronos glTF-Validator first)
test: $(STAMP) $(KERNELS_STAMP) $(NODE_STAMP)
	$(PY) -m pytest -q

## fuzz: the mutation properties on random examples (not the suite's fixed ones) for about ten
## minutes: FUZZ_SECONDS of hypothesis time shared by the properties, FUZZ_EXAMPLES at most per
## property, FUZZ_SEED to replay a run (printed first)
FUZZ_SECONDS ?= 480
FUZZ_EXAMPLES ?= 5000
ifndef FUZZ_SEED
FUZZ_SEED := $(shell od -An -N4 -tu4 /dev/urandom | tr -d ' ')
endif
fuzz: $(STAMP) $(KERNELS_STAMP)
	@echo "fuzz seed $(FUZZ_SEED) (replay: make fuzz FUZZ_SEED=$(FUZZ_SEED))"
	DWSKIN_FUZZ=1 FUZZ_SECONDS=$(FUZZ_SECONDS) FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q -rfs \
		-p no:cacheprovider --hypothesis-seed=$(FUZZ_SEED) tests/test_mutation.py tests/test_fuzz_e2e.py

## samples: regenerate samples/arm.glb and samples/leg.glb
samples: $(STAMP)
	$(PY) samples/make_samples.py

## bench: speed and memory, as ratios measured side by side in one run (three.js in Node for one row)
bench: $(STAMP) $(KERNELS_STAMP) $(NODE_STAMP)
	$(PY) -m benchmarks

## clean: remove the venv, node_modules and generated outputs
clean:
	rm -rf $(VENV) node_modules build *.egg-info .pytest_cache out bench-out dwskin/_aot
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
