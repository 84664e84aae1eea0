#!/usr/bin/env bash
# Sets up .venv if needed, then runs the main job on the shipped weights: a search (CEM, then
# refinement) for each goal corner and one for all four, each found program judged on unseen
# starts (leaps-mj demo, about 4 minutes on 2 cores; --refine 0: CEM alone, about 30 s).
# Extra arguments go to `leaps-mj demo` (e.g. --out DIR, --seed S, --train, --no-video).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
leaps-mj demo "$@"
