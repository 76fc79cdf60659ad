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
	@echo "the live view: http://127.0.0.1:8080/ (Foxglove: ws://127.0.0.1:8765); its URL with the token follows"
	$(BIN)/skynet loopback deploy/missions/bridge-ch6.toml --view 127.0.0.1:8080 --out runs/$$(date -u +%Y%m%dT%H%M%SZ)

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
