# Two commands on a fresh machine: `make demo` and `make test`. Everything else is optional.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
EXTRAS ?= test,hw

.PHONY: demo test bench study clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

# The paper's replication study in the kinematic simulator: tables on the terminal, CSVs and figures in out/paper.
demo: $(STAMP)
	$(VENV)/bin/gazefg study studies/paper.toml --out out/paper --overwrite

test: $(STAMP)
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) bench/decision.py --json out/bench/decision.json
	$(PY) bench/estimators.py --json out/bench/estimators.json

clean:
	rm -rf $(VENV) out build *.egg-info
