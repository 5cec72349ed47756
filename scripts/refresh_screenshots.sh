#!/usr/bin/env bash
# Refresh the studio screenshots in docs/img/ (studio-lineup.png 1280x800,
# studio-mobile.png 390x844, studio-fit.png and studio-refit-refused.png 1280x800) from one run of the browser
# end-to-end tests.
#
#   bash scripts/refresh_screenshots.sh          # uses .venv/bin/python, else python3
#   PYTHON=/path/to/python bash scripts/refresh_screenshots.sh
#
# The test itself writes its screenshots to a temporary folder, so that running the suite
# never rewrites committed files; this script is the one explicit way to update them. It
# needs what the test needs (Chromium, node_modules, Redis on 127.0.0.1:6379), and a skip
# counts as a failure here: the pictures are copied only from a run that passed.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ -z "${PYTHON:-}" ]; then
  if [ -x .venv/bin/python ]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
shots=$(mktemp -d)
trap 'rm -rf "$shots"' EXIT

LINEUP_SCREENSHOT_DIR="$shots" LINEUP_STRICT_SKIPS=1 \
  PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" \
  "$PYTHON" -m pytest tests/studio/test_studio_e2e.py -x -q -p no:cacheprovider

for name in studio-lineup.png studio-mobile.png studio-fit.png studio-refit-refused.png; do
  if [ ! -s "$shots/$name" ]; then
    echo "refresh_screenshots: the test passed but wrote no $name" >&2
    exit 1
  fi
  cp "$shots/$name" "docs/img/$name"
  echo "docs/img/$name"
done
