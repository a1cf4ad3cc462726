# Set-up and the two entry points. `make run` and `make test` each create the
# local virtual environment (.venv) with the pinned dependency tree first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench clean

$(STAMP): pyproject.toml requirements.lock
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --disable-pip-version-check -r requirements.lock
	$(BIN)/pip install -q --disable-pip-version-check --no-deps -e .
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/batchnav eval --scenario clutter --policy state_machine --out results/default

test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadgroup --no-loadscope-reorder

bench: $(STAMP)
	$(BIN)/batchnav bench --batch-sizes 64 --lidar-batches 256 --baseline-episodes 4 --time-limit 10

clean:
	rm -rf $(VENV) results
