# The two commands a newcomer runs: `make demo` and `make test`. Each creates/updates .venv itself.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.race-installed

.PHONY: demo test venv bench clean

PLUGIN := plugins/lerobot_robot_race_sim_so101

$(STAMP): pyproject.toml $(PLUGIN)/pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -e '.[all,dev]' -e $(PLUGIN)
	$(BIN)/python -m pip check
	touch $(STAMP)

venv: $(STAMP)

test: venv
	$(BIN)/ruff check racecli tests benchmarks scripts plugins
	$(BIN)/mypy
	HF_HUB_OFFLINE=1 $(BIN)/python -m pytest

demo: venv
	HF_HUB_OFFLINE=1 bash scripts/demo.sh

bench: venv
	$(BIN)/python benchmarks/bench_retime.py

clean:
	rm -rf $(VENV) out
