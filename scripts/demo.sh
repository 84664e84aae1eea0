#!/usr/bin/env bash
# Sets up .venv if needed, then runs the main job: check a program, run it on the MuJoCo arena
# with explanations, render it to video, log it for Rerun, evaluate it on every goal corner, then
# search a program for one corner and judge it on held-out starts.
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
echo "== leaps-mj search --goal 1,1 --seed 0 --out $out/search   (the shipped VAE and meta-controller)"
rm -rf "$out/search"
leaps-mj search --goal 1,1 --seed 0 --out "$out/search"
echo
echo "outputs in $out/: run.mp4 (video), run.rrd (replay with: rerun $out/run.rrd),"
echo "  search/: best.prog, result.json, cem.png, best.mp4, best.rrd"
