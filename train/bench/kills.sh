#!/usr/bin/env bash
# SIGKILLs at random moments of ACT and DP training runs (train/tests/cli/kills.rs): prints, per
# architecture, the kills, the steps each resume started from, the unreadable checkpoints (0)
# and how many of the final checkpoint's tensors differ from an uninterrupted run's (0).
# Usage: train/bench/kills.sh [KILLS]   (default 20; CI runs 3 as part of `cargo test`)
set -euo pipefail
cd "$(dirname "$0")/../.."
ZM_KILLS="${1:-20}" cargo test -p zm-train --test cli survives_sigkills -- --nocapture --test-threads 1 2>&1 |
  grep -oE 'kills (act|diffusion): .*|test result.*'
