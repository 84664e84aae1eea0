#!/usr/bin/env bash
# Remakes the shipped neural baseline: leaps_mj/weights/ppo_neural.zip (an SB3 PPO MlpPolicy that
# acts on primitives of leaps_mj/Arena-v0, all four corners), ppo_neural.json (its card: command,
# env steps, wall time, held-out figures, curve) and docs/ppo_neural_curve.png.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-.venv/bin/python}
RUN=${RUN:-runs/neural_shipped}
STEPS=${STEPS:-2000000}
cmd=(baseline ppo-neural --goal all --seed 0 --env-steps "$STEPS" --heldout-per-corner 1000 \
  --out "$RUN")
"$PY" -m leaps_mj.cli "${cmd[@]}"
"$PY" - "$RUN" "leaps-mj ${cmd[*]}" <<'PYEOF'
import json, shutil, sys
from pathlib import Path

run, command = Path(sys.argv[1]), sys.argv[2]
doc = json.loads((run / "result.json").read_text())
card = {
    "command": command,
    "env_steps": doc["env_steps"],
    "seconds": doc["seconds"],
    "config": doc["config"],
    "heldout": {"config": doc["heldout"]["config"], "overall": doc["heldout"]["overall"],
                "corners": doc["heldout"]["corners"]},
    "curve": doc["curve"][::10] + doc["curve"][-1:],  # every 10th rollout, and the last
    "figure": "docs/ppo_neural_curve.png",
}
shutil.copyfile(run / "policy.zip", "leaps_mj/weights/ppo_neural.zip")
Path("leaps_mj/weights/ppo_neural.json").write_text(json.dumps(card, indent=1) + "\n")
shutil.copyfile(run / "training_curve.png", "docs/ppo_neural_curve.png")
print(f"ppo_neural.zip: {card['env_steps']} steps, {card['seconds']:.0f}s, held-out success "
      f"{100 * card['heldout']['overall']['success_rate']:.1f}%")
PYEOF
