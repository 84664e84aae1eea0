#!/usr/bin/env bash
# Creates .venv if it is missing and installs the project with its dev extra; sourced by the
# other scripts. Re-installs only when pyproject.toml changed since the last set-up.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "leaps_mj needs Python >= 3.11; $PYTHON is $("$PYTHON" --version 2>&1)." >&2
  echo "Set PYTHON=/path/to/python3.11 and run again." >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  echo "setting up .venv with $("$PYTHON" --version)"
  "$PYTHON" -m venv .venv
fi
# Extras to install: dev (tests, lint, build) by default; scripts/test.sh adds ray.
EXTRAS=${EXTRAS:-dev}
stamp=.venv/.leaps_mj-installed
want=$( (cat pyproject.toml; echo "$EXTRAS") | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  # The CPU build of torch first, so nothing below pulls a multi-GB CUDA build.
  .venv/bin/python -m pip install --quiet "torch==2.13.0"
  .venv/bin/python -m pip install --quiet -e ".[$EXTRAS]"
  echo "$want" > "$stamp"
fi
export PATH="$PWD/.venv/bin:$PATH"
