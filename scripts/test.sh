#!/usr/bin/env bash
# Install stiffopt with its test extras into .venv and run the test suite (the README's test command).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e '.[test]'
if [ -d examples/plugin_example ]; then .venv/bin/python -m pip install -q -e examples/plugin_example; fi
.venv/bin/stiffopt warmup >/dev/null || echo "stiffopt warmup failed: kernels will compile on first use"
if [ -x scripts/install_browser.sh ]; then bash scripts/install_browser.sh || echo "browser install failed: browser tests will be skipped"; fi
exec .venv/bin/python -m pytest "$@"
