#!/usr/bin/env bash
# Build the documentation site into site/ (open site/index.html): execute the tutorial
# notebooks that changed into docs/tutorials/ (docs/execute_notebooks.py; --force executes
# them all), then `mkdocs build --strict` (every warning an error). Needs the docs extra:
# python -m pip install -e ".[docs]" (mkdocs-jupyter brings nbclient, ipykernel and jupytext).
set -euo pipefail
cd "$(dirname "$0")/.."
python docs/execute_notebooks.py "$@"
python -m mkdocs build --strict
