#!/usr/bin/env bash
# Sets up .venv if needed, then runs the main job: check a program, run it on the MuJoCo arena
# with explanations, render it to video, log it for Rerun, and evaluate it on every goal corner.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
out=${OUT:-out/demo}
mkdir -p "$out"
prog=examples/seek_goal.prog

echo "== leaps-mj check $prog"
leaps-mj check "$prog"
echo
echo "== leaps-mj run $prog --mode cyclic --seed 6 --explain --video $out/run.mp4 --rrd $out/run.rrd"
leaps-mj run "$prog" --mode cyclic --seed 6 --explain --video "$out/run.mp4" --rrd "$out/run.rrd"
echo
echo "== leaps-mj eval $prog --mode cyclic --per-corner 50 --seed 0"
leaps-mj eval "$prog" --mode cyclic --per-corner 50 --seed 0
echo
echo "outputs in $out/: run.mp4 (video), run.rrd (replay with: rerun $out/run.rrd)"
