# pre-commit hooks: the same checks `make test` runs first, before each commit.
# Install once with `.venv/bin/pip install pre-commit && .venv/bin/pre-commit install`.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: import-linter
        name: import-linter (layers, no Qt in the core)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy (pyproject [tool.mypy] files)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
