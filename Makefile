# AcetaDesk: `make demo` sets everything up and runs the sample case; `make test` runs the tests.
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-fast lint lock bench bundle deb gui clean screenshots

setup:
	./scripts/setup.sh

demo: setup
	$(BIN)/acetadesk demo --out out/demo

test: setup
	$(BIN)/ruff check acetadesk tests bench scripts packaging
	$(BIN)/ruff format --check acetadesk tests bench scripts packaging
	$(BIN)/lint-imports
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

test-fast: setup
	$(BIN)/python -m pytest -q -x -m "not gui and not slow"

lock: setup
	./scripts/lock.sh

lint: setup
	$(BIN)/ruff check acetadesk tests bench scripts packaging
	$(BIN)/ruff format --check acetadesk tests bench scripts packaging
	$(BIN)/lint-imports
	$(BIN)/mypy

bench: setup
	$(BIN)/python bench/run_all.py

gui: setup
	$(BIN)/acetadesk gui --sample

bundle: setup
	./packaging/build_linux.sh

deb: bundle
	./packaging/build_deb.sh
	./packaging/check_deb.sh

# docs/screenshots from the full-size sample case in the real window (minutes: the filter and
# CuraEngine at full size); the slices of a real CT too when ../shared/data has one, into out/
# (its terms forbid redistribution: never committed)
REAL_CT := ../shared/data/pelvic-fracture-001/001_pelvis_bone_only.nii.gz
screenshots: setup
	$(BIN)/python scripts/update_screenshots.py
	if [ -f $(REAL_CT) ]; then $(BIN)/python scripts/update_screenshots.py --ct $(REAL_CT) --out out/screenshots-real; fi

clean:
	rm -rf out build dist .pytest_cache tests/_artifacts
