#!/usr/bin/env bash
# Install stiffopt into .venv and run the main job: the bundled iiwa14 drilling study.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q -e .
.venv/bin/stiffopt warmup >/dev/null || echo "stiffopt warmup failed: kernels will compile on first use"
if [ -f examples/drilling.yaml ] && .venv/bin/stiffopt study --help >/dev/null 2>&1; then
  exec .venv/bin/stiffopt study examples/drilling.yaml --out results/ "$@"
else
  exec .venv/bin/stiffopt compliance --robot iiwa14 --q "0 30 0 -60 0 60 0" --deg --wrench "0 0 -50 0 0 0"
fi
