#!/usr/bin/env bash
# Same-run batch-1 latency ratios of zm-infer against the PyTorch peer (torch_ref.py's models,
# 2 threads), interleaved so that a change in machine load hits both sides alike.
#
# usage: infer/bench/ratio.sh {act|diffusion} [ROUNDS] [RUNS]
#   needs a release build (cargo build --release -p zm-infer) and the peer venv
#   (/work/shared/ref/setup.sh); prints one JSON line per measurement.
set -euo pipefail
arch=${1:?act or diffusion}
rounds=${2:-2}
runs=${3:-10}
root=$(cd "$(dirname "$0")/../.." && pwd)
zm=${ZM_INFER:-${CARGO_TARGET_DIR:-$root/target}/release/zm-infer}
py=${ZM_REF_PYTHON:-/root/.cache/zm-ref-venv/bin/python}
size=lerobot   # the size torch_ref.py builds (DP: LeRobot defaults, one shared ResNet)
export RAYON_NUM_THREADS=2
for _ in $(seq "$rounds"); do
  "$py" "$root/infer/bench/torch_infer.py" "$arch" --threads 2 --reps "$runs" 2>/dev/null
  "$zm" bench --arch "$arch" --size "$size" --runs "$runs" --warmup 2 --json | tr -d '\n '
  echo
done
