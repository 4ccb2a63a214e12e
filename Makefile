# walkassist: the two front-door commands are `make demo` and `make test`.
# Every target creates .venv if missing and installs the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Small-matrix numerics: one BLAS thread per process (see docs/architecture.md).
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: venv fmus demo test paper bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24" "setuptools>=68" wheel
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

# Every slave module of fmu_build/slaves/ becomes build/fmus/<name>.fmu (reproducible).
fmus: $(STAMP)
	$(BIN)/walkassist build --out build/fmus

demo: fmus
	$(BIN)/walkassist run --scenario paper-flat-16 --out runs/demo.mcap
	$(BIN)/walkassist analyze runs/demo.mcap --out runs/demo-report

test: fmus
	$(BIN)/python -m pytest

bench: fmus
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done

# The paper's four scenarios, their figures and the claims table (docs/analysis.md).
PAPER_SCENARIOS := paper-flat-6 paper-flat-10 paper-flat-16 paper-slope-16
# and each once more with the paper's constant walking speed as a hard band [m/s]
SPEED_BAND := 0.02
paper: fmus
	mkdir -p runs/paper
	for s in $(PAPER_SCENARIOS); do \
	  $(BIN)/walkassist run --scenario $$s --out runs/paper/$$s.mcap || exit 1; \
	  $(BIN)/walkassist run --scenario $$s --param controller.speed_band=$(SPEED_BAND) \
	    --out runs/paper/$$s-band.mcap || exit 1; done
	$(BIN)/python -m walkassist.analysis.paper runs/paper --out runs/paper/report

clean:
	rm -rf build runs .pytest_cache
