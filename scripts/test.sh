#!/usr/bin/env bash
# Sets up .venv if needed, then runs ruff (format + lint) and the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS=dev,ray source scripts/setup.sh   # the sweep's tests start a real local Ray instance
ruff format --check .
ruff check .
python -m pytest "$@"
