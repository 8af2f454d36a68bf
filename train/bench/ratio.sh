#!/usr/bin/env bash
# Same-run training-step comparison of zm-train against the PyTorch peer (torch_ref.py's
# LeRobot ACT / DP, AdamW step), 2 threads each, interleaved per architecture so that a change
# in machine load hits both sides alike.
#
# usage: train/bench/ratio.sh [STEPS]
#   needs a release build (cargo build --release -p zm-train) and the peer venv
#   (/work/shared/ref/setup.sh); prints the peer's JSON line (train_step_ms_bB) and its peak RSS,
#   then zm-train's --bench-step JSON line (median_ms, peak_rss_mb), per architecture.
set -euo pipefail
steps=${1:-3}
root=$(cd "$(dirname "$0")/../.." && pwd)
zm=${ZM_TRAIN:-${CARGO_TARGET_DIR:-$root/target}/release/zm-train}
py=${ZM_REF_PYTHON:-/root/.cache/zm-ref-venv/bin/python}
ref=${ZM_REF_SCRIPT:-$root/../shared/ref/torch_ref.py}
export RAYON_NUM_THREADS=2
for arch in act diffusion; do
  batch=8
  [ "$arch" = diffusion ] && batch=4
  echo "== $arch, batch $batch"
  /usr/bin/time -f "peer_peak_rss_kb %M" "$py" "$ref" "$arch" --threads 2 \
    --reps $((2 * steps)) --train-batch "$batch" 2>&1 | grep -v -i warning | tail -2
  "$zm" --bench-step --arch "$arch" --batch-size "$batch" --bench-steps "$steps" | tail -1
done
