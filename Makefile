# SkyNet: two commands on a fresh machine.
#   make demo   -- fly the loopback mission (3 SITL Solos, 3 agents, gateway, RCU)
#   make test   -- run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv test bench demo clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

demo: $(STAMP)
	$(BIN)/skynet loopback deploy/missions/bridge-ch6.toml --out runs/$$(date -u +%Y%m%dT%H%M%SZ)

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
