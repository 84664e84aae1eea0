#!/usr/bin/env bash
# Sets up .venv if needed, then runs ruff (format + lint) and the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
ruff format --check .
ruff check .
python -m pytest "$@"
