#!/usr/bin/env bash
# Set up a virtual environment, install the project with its test tools, then run
# lint, format check, type check and the whole test suite. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q -e '.[dev]'
# MAVProxy (the interoperability test's router) without its GUI dependencies: they pull
# opencv-python, which would shadow opencv-python-headless (REFERENCE §5); its runtime
# dependencies are in the dev extra
.venv/bin/python -m pip install -q --no-deps 'MAVProxy>=1.8.70'
# compile the EKF's numba kernels into their on-disk cache once, before the suite's many
# processes (companions, campaign workers) start: a cold first compile takes ~8 s, which a
# real-time companion must not spend while its boards wait (see the README)
.venv/bin/python -c "from iauv_toolbox.estimation import ekf_kernels; from iauv_toolbox.perception import hamming; ekf_kernels.load(); hamming.load(); import sim.pixel_kernels, sim.view_culling; sim.pixel_kernels.load(); sim.view_culling.compiled()"
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
export MUJOCO_GL=egl
.venv/bin/python -m pytest -n 2 --dist loadgroup "$@"
