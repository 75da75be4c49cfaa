# Two commands on a fresh clone with nothing but Python 3.10-3.12 installed:
#   make smoke   set up .venv and run the main job, the whole paper at smoke size (results/smoke/)
#   make test    set up .venv and run the test suite (the quick one; `make test-slow` runs the long checks)
# Each creates .venv and installs the project into it when missing (again when pyproject.toml
# changed). EXTRAS picks the optional dependencies: `make test EXTRAS=test,ray,slurm,rl` as CI does.
PYTHON ?= python3
EXTRAS ?= test
VENV := .venv
comma := ,
STAMP := $(VENV)/.installed-$(subst $(comma),-,$(EXTRAS))

.PHONY: smoke test test-slow setup

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q -e ".[$(EXTRAS)]"
	touch $@

smoke: $(STAMP)
	$(VENV)/bin/voxtai study --config configs/smoke.toml --out results/smoke

test: $(STAMP)
	$(VENV)/bin/python -m pytest

test-slow: $(STAMP)
	$(VENV)/bin/python -m pytest -m slow
