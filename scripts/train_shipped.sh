#!/usr/bin/env bash
# Remakes every shipped weight file: leaps_mj/weights/vae.pt (the default VAE of load_vae) and
# leaps_mj/weights/vae.json (its test-split metrics and training time).
#
#   scripts/train_shipped.sh            # dataset (seed 0), training (seed 0), evaluation, export
#   RESUME=1 scripts/train_shipped.sh   # continue an interrupted training run
#
# Everything is seeded: the dataset is the same bytes on every machine; the weights are the same
# up to floating-point differences between machines and thread counts.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-.venv/bin/python}
DATA=${DATA:-data/programs}
RUN=${RUN:-runs/vae_shipped}
EPOCHS=${EPOCHS:-10}
WARMUP=${WARMUP:-200}  # the shipped VAE's warm-up (TrainConfig's default is 2000 since)
THREADS=${THREADS:-2}

if [[ ! -f "$DATA/train.txt" ]]; then
  "$PY" -m leaps_mj.cli dataset --n 50000 --seed 0 --out "$DATA"
fi
resume=()
if [[ -n "${RESUME:-}" ]]; then resume=(--resume); fi
start=$(date +%s)
"$PY" -m leaps_mj.cli train-vae --data "$DATA" --out "$RUN" --epochs "$EPOCHS" --seed 0 \
  --warmup-steps "$WARMUP" --threads "$THREADS" "${resume[@]}"
wall=$(( $(date +%s) - start ))
"$PY" -m leaps_mj.cli eval-vae "$RUN/checkpoint.pt" --data "$DATA" --split test --json \
  --threads "$THREADS" > "$RUN/eval_test.json"
"$PY" - "$RUN" "$wall" <<'PYEOF'
import json, sys
from pathlib import Path

from leaps_mj.vae.checkpoint import export_weights, load_checkpoint

run = Path(sys.argv[1])
out = Path("leaps_mj/weights")
out.mkdir(exist_ok=True)
export_weights(run / "checkpoint.pt", out / "vae.pt")
ckpt = load_checkpoint(run / "checkpoint.pt")
report = json.loads((run / "eval_test.json").read_text())
report["checkpoint"] = "leaps_mj/weights/vae.pt"
report["train_config"] = ckpt["train_config"]
report["epochs"] = ckpt["epoch"]
# Epoch times (training + per-epoch validation) summed over all runs, and this command's wall time
# (data loading included; only the last run when it was resumed).
report["train_seconds"] = round(sum(h["seconds"] for h in ckpt["history"]), 1)
report["train_wall_seconds_last_run"] = int(sys.argv[2])
(out / "vae.json").write_text(json.dumps(report, indent=2) + "\n")
print(f"{out / 'vae.pt'}: {(out / 'vae.pt').stat().st_size / 1e6:.2f} MB, "
      f"trained {report['train_seconds']:.0f}s, test {json.dumps(report['metrics'])}")
PYEOF
