#!/usr/bin/env bash
# Sets up .venv if needed, then runs the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
echo "== leaps-mj check examples/spec_example.prog"
leaps-mj check examples/spec_example.prog
