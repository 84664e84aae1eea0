#!/usr/bin/env bash
# Sets up .venv if needed, then runs the main job on the shipped weights: a CEM search for each
# goal corner and one for all four, each found program judged on unseen starts (leaps-mj demo).
# Extra arguments go to `leaps-mj demo` (e.g. --out DIR, --seed S, --train, --no-video).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
leaps-mj demo "$@"
