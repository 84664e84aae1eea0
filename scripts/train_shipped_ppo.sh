#!/usr/bin/env bash
# Remakes the shipped meta-controller for the shipped VAE: leaps_mj/weights/meta_controller.zip
# (SB3 PPO), meta_controller.json (its card: command, seed, timesteps, wall time, VAE fingerprint,
# training curve) and the figures docs/meta_controller_curve.png, docs/meta_controller_poses.png.
#
#   scripts/train_shipped_ppo.sh              # train (seed 0), then export
#   RESUME=1 scripts/train_shipped_ppo.sh     # continue an interrupted run
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-.venv/bin/python}
RUN=${RUN:-runs/ppo_shipped}
TIMESTEPS=${TIMESTEPS:-20000}
SEED=${SEED:-0}

resume=()
if [[ -n "${RESUME:-}" ]]; then resume=(--resume); fi
cmd=(train-ppo --out "$RUN" --timesteps "$TIMESTEPS" --seed "$SEED" --mode cyclic)
start=$(date +%s)
"$PY" -m leaps_mj.cli "${cmd[@]}" "${resume[@]}"
wall=$(( $(date +%s) - start ))
"$PY" - "$RUN" "$wall" "leaps-mj ${cmd[*]}" <<'PYEOF'
import json, shutil, sys
from pathlib import Path

run, wall, command = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
out = Path("leaps_mj/weights")
card = json.loads((run / "card.json").read_text())
card["command"] = command
card["wall_seconds_last_run"] = wall
card["vae"]["path"] = "leaps_mj/weights/vae.pt"
card["figures"] = ["docs/meta_controller_curve.png", "docs/meta_controller_poses.png"]
shutil.copyfile(run / "checkpoint.zip", out / "meta_controller.zip")
(out / "meta_controller.json").write_text(json.dumps(card, indent=1) + "\n")
shutil.copyfile(run / "training_curve.png", "docs/meta_controller_curve.png")
shutil.copyfile(run / "final_poses.png", "docs/meta_controller_poses.png")
print(f"{out / 'meta_controller.zip'}: {card['timesteps_done']} episodes, {card['seconds']:.0f}s")
PYEOF
