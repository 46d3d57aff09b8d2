# Contributors: `pip install pre-commit && pre-commit install` runs the suite's lint checks before
# each commit (tests/test_layers.py runs the same in `make test`).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: import-linter
        name: import contracts (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types: [python]
