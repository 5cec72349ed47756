#!/usr/bin/env bash
# Install Lineup into ./.venv (and the front-end / test tools with --test).
#
#   bash scripts/install.sh          # library, CLI, service, worker, neural, CAD, renders
#                                    # (the `all` extra) and the Python client
#   bash scripts/install.sh --test   # + test dependencies, node_modules, headless Chromium
#
# torch: pinned and installed first (TORCH_VERSION; the Dockerfile pins the same one),
# so the rest of the install never picks another build. It comes from wherever pip is
# configured to look; for the CPU build (no multi-GB CUDA libraries) point pip at
# PyTorch's CPU index (PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu) or,
# offline, at a folder holding the CPU wheel (PIP_FIND_LINKS=/path/to/wheels).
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
TORCH_VERSION=2.13.0
if ! python -c "import torch" >/dev/null 2>&1; then
  python -m pip install -q "torch==${TORCH_VERSION}"
fi
# the root distribution with every extra the README documents (test: + the test tools),
# and the client, which is its own distribution (lineup_client/pyproject.toml)
if [ $want_test = 1 ]; then
  python -m pip install -q -e ".[all,test]" -e ./lineup_client
else
  python -m pip install -q -e ".[all]" -e ./lineup_client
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
