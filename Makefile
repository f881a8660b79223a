# Every target creates and uses .venv, so a fresh machine needs only python3 and make.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo eval test test-slow test-hil bench lint clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[plot,test,lint]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/pchps demo --plot out/demo.png

eval: $(STAMP)
	$(BIN)/pchps eval --plot out/eval

test: $(STAMP)
	$(BIN)/python -m pytest

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

test-hil: $(STAMP)
	$(BIN)/python tools/run_hil.py

bench: $(STAMP)
	$(BIN)/pchps bench plant --json
	$(BIN)/pchps bench loop --seconds 60 --json
	$(BIN)/pchps bench loop --seconds 60 --priority 80 --json || echo "bench loop: SCHED_FIFO not permitted here"
	$(BIN)/python bench/controller_step.py
	$(BIN)/python bench/fault_table.py
	$(BIN)/python bench/ipc_flood.py --seconds 4
	$(BIN)/python bench/loop_floor.py --seconds 20 --work-us 50
	$(BIN)/python bench/cycle_parts.py
	$(BIN)/pchps bench loop --seconds 30 --priority 80 --sections --no-cyclictest --json || echo "bench loop --sections: SCHED_FIFO not permitted here"

lint: $(STAMP)
	$(BIN)/ruff check pchps_daemon tests tools bench
	$(BIN)/mypy

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
