#!/usr/bin/env bash
# Set up a virtual environment, install the project with its test tools, then run
# lint, format check, type check and the whole test suite. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q -e '.[dev]'
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
export MUJOCO_GL=egl
.venv/bin/python -m pytest -n 2 "$@"
