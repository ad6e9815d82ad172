# AcetaDesk: `make demo` sets everything up and runs the sample case; `make test` runs the tests.
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-fast lint lock bench bundle deb gui clean

setup:
	./scripts/setup.sh

demo: setup
	$(BIN)/acetadesk demo --out out/demo

test: setup
	$(BIN)/ruff check acetadesk tests bench scripts packaging
	$(BIN)/ruff format --check acetadesk tests bench scripts packaging
	$(BIN)/python -m pytest -q

test-fast: setup
	$(BIN)/python -m pytest -q -x -m "not gui and not slow"

lock: setup
	./scripts/lock.sh

lint: setup
	$(BIN)/ruff check acetadesk tests bench scripts packaging
	$(BIN)/ruff format --check acetadesk tests bench scripts packaging

bench: setup
	$(BIN)/python bench/run_all.py

gui: setup
	$(BIN)/acetadesk gui --sample

bundle: setup
	./packaging/build_linux.sh

deb: bundle
	./packaging/build_deb.sh
	./packaging/check_deb.sh

clean:
	rm -rf out build dist .pytest_cache tests/_artifacts
