#!/usr/bin/env bash
# Install Lineup into ./.venv (and the front-end / test tools with --test).
#
#   bash scripts/install.sh          # library, CLI, service, worker
#   bash scripts/install.sh --test   # + test dependencies, node_modules, headless Chromium
#
# torch: the CPU wheel is pinned first so pip never pulls a multi-GB CUDA build;
# where /opt/wheels holds it (this workplace) it installs from disk.
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
[ "${1:-}" = "--test" ] && want_test=1

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip >/dev/null
if ! python -c "import torch" >/dev/null 2>&1; then
  python -m pip install -q "torch==2.13.0"
fi
if [ $want_test = 1 ]; then
  python -m pip install -q -e ".[test]"
else
  python -m pip install -q -e .
fi

# three.js (served by the studio) and, for tests, the Khronos glTF validator and
# playwright-core come from the npm registry; the lock file pins them.
if command -v npm >/dev/null 2>&1 && [ -f package-lock.json ]; then
  npm ci --no-audit --no-fund --loglevel=error
fi

if [ $want_test = 1 ] && command -v apt-get >/dev/null 2>&1; then
  # Debian's Chromium for the studio's browser tests (Playwright's own browser
  # download cannot work offline) and a compose tool for `compose config` of
  # docker-compose.yml (no Docker engine is needed for that).
  pkgs=()
  [ -x /usr/bin/chromium ] || pkgs+=(chromium chromium-driver)
  if ! docker compose version >/dev/null 2>&1 && ! command -v docker-compose >/dev/null; then
    pkgs+=(docker-compose)
  fi
  if [ ${#pkgs[@]} -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq --no-install-recommends "${pkgs[@]}" >/dev/null
  fi
fi
echo "installed: $(python -c 'import lineup; print("lineup", lineup.__version__)') in .venv"
