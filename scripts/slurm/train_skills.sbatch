#!/usr/bin/env bash
#SBATCH --job-name=zm-train
#SBATCH --array=0-8
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=8
#SBATCH --time=24:00:00
#SBATCH --requeue
#SBATCH --output=%x-%A_%a.out
#
# Train every skill of a curated dataset root on a Slurm cluster: one array task per skill,
# one GPU each. Skills train independently, so this is the whole scale-out; there is no
# distributed engine.
#
#   sbatch scripts/slurm/train_skills.sbatch DATA_ROOT OUT_ROOT
#   ZM_DRY_RUN=1 scripts/slurm/train_skills.sbatch DATA_ROOT OUT_ROOT   # print, run nothing
#
# Run `scripts/slurm/train_skills.sbatch --help` for the inputs, the layout and the settings.

set -euo pipefail

# The order of zm_datasets::taxonomy::Skill::ALL: SLURM_ARRAY_TASK_ID i trains SKILLS[i].
SKILLS=(hinge_opening hinge_closing slide_opening slide_closing pouring picking placing cutting stirring)

usage() {
    cat <<'EOF'
Usage: train_skills.sbatch [--dry-run] [DATA_ROOT [OUT_ROOT]]

Trains one skill per Slurm array task (--array=0-8, one GPU per task) with zm-train.

  DATA_ROOT  a curated dataset root, one sub-directory per skill as `zm-data curate --out
             DATA_ROOT` (without --skill) writes it: DATA_ROOT/<skill>/manifest.json.
             Argument 1, or $ZM_DATA_ROOT.
  OUT_ROOT   where the runs go, laid out as zm-ablate lays out its policies:
             OUT_ROOT/policies/<skill>/<arch>-<variant>/ (checkpoints/{last,best}, summary.json).
             Argument 2, or $ZM_OUT_ROOT (default: out/cluster).

Task i trains skill i of: hinge_opening hinge_closing slide_opening slide_closing pouring
picking placing cutting stirring. A skill without DATA_ROOT/<skill>/manifest.json is skipped
with a message (the task succeeds). A run with summary.json is finished and skipped; a run with
checkpoints/last (a preempted or requeued task) continues with `zm-train --resume`.

  --dry-run, ZM_DRY_RUN=1  print the zm-train command of every array task (only task
                           $SLURM_ARRAY_TASK_ID or $ZM_TASK when set), then the zm-robot eval
                           command of each trained skill; runs nothing, needs neither Slurm
                           nor the binaries
  -h, --help               this text

Settings (environment):
  ZM_ARCH         act | diffusion                         (default: act)
  ZM_DEVICE       zm-train --device: cpu | wgpu | cuda    (default: cuda; a cuda run needs
                  `cargo build --release -p zm-train --features cuda`)
  ZM_VARIANT      the data variant in the run folder name (default: ours, i.e. zm-data
                  curate's defaults: SfM, relT+relO)
  ZM_CONFIG       zm-train --config FILE                  (default: none, the paper preset)
  ZM_EPOCHS       zm-train --epochs N                     (default: the preset's)
  ZM_TRAIN_BIN    the zm-train binary                     (default: zm-train on PATH)
  ZM_ROBOT_BIN    the zm-robot binary, in the printed eval commands (default: zm-robot)
  ZM_EVAL_TRIALS  --trials of the printed eval commands   (default: 50)
EOF
}

dry_run="${ZM_DRY_RUN:-0}"
positional=()
while (($#)); do
    case "$1" in
        -h | --help)
            usage
            exit 0
            ;;
        --dry-run)
            dry_run=1
            ;;
        -*)
            echo "error: unknown option $1 (see --help)" >&2
            exit 2
            ;;
        *)
            positional+=("$1")
            ;;
    esac
    shift
done
if ((${#positional[@]} > 2)); then
    echo "error: at most two arguments, DATA_ROOT and OUT_ROOT (see --help)" >&2
    exit 2
fi
case "$dry_run" in
    "" | 0) dry_run=0 ;;
    *) dry_run=1 ;;
esac

data_root="${positional[0]:-${ZM_DATA_ROOT:-}}"
out_root="${positional[1]:-${ZM_OUT_ROOT:-out/cluster}}"
if [[ -z "$data_root" ]]; then
    echo "error: no dataset root: pass DATA_ROOT or set ZM_DATA_ROOT (see --help)" >&2
    exit 2
fi
arch="${ZM_ARCH:-act}"
device="${ZM_DEVICE:-cuda}"
variant="${ZM_VARIANT:-ours}"
train_bin="${ZM_TRAIN_BIN:-zm-train}"
robot_bin="${ZM_ROBOT_BIN:-zm-robot}"
trials="${ZM_EVAL_TRIALS:-50}"
case "$arch" in
    act | diffusion) ;;
    *)
        echo "error: ZM_ARCH=$arch: expected act or diffusion" >&2
        exit 2
        ;;
esac

# One shell-quoted line, so what is printed is what runs.
quoted() {
    local out="" word
    for word in "$@"; do
        out+="${out:+ }$(printf '%q' "$word")"
    done
    printf '%s\n' "$out"
}

cmd=()
run_dir() { printf '%s/policies/%s/%s-%s' "$out_root" "$1" "$arch" "$variant"; }

# Sets `cmd` to the zm-train command of task $1 and returns 0; or says why there is nothing to
# train and returns 1 (no dataset) or 3 (trained already).
train_command() {
    local task="$1" skill data out
    skill="${SKILLS[$task]}"
    data="$data_root/$skill"
    out="$(run_dir "$skill")"
    if [[ ! -f "$data/manifest.json" ]]; then
        echo "task $task: skip $skill: no curated dataset at $data (no manifest.json; make it with zm-data curate)"
        return 1
    fi
    if [[ -f "$out/summary.json" ]]; then
        echo "task $task: skip $skill: already trained ($out/summary.json)"
        return 3
    fi
    cmd=("$train_bin" --arch "$arch" --data "$data" --skill "$skill" --out "$out" --device "$device" --no-progress)
    if [[ -n "${ZM_CONFIG:-}" ]]; then
        cmd+=(--config "$ZM_CONFIG")
    fi
    if [[ -n "${ZM_EPOCHS:-}" ]]; then
        cmd+=(--epochs "$ZM_EPOCHS")
    fi
    # A preempted or requeued task continues its run (zm_core::atomic keeps a `.last.prev`
    # aside that zm-train restores when a kill fell between two renames).
    if [[ -f "$out/checkpoints/last/train/state.json" || -f "$out/checkpoints/.last.prev/train/state.json" ]]; then
        cmd+=(--resume)
    fi
    return 0
}

eval_command() {
    quoted "$robot_bin" eval --skill "$1" --trials "$trials" --seed 0 --checkpoint "$(run_dir "$1")/checkpoints/best"
}

check_task() {
    if [[ ! "$1" =~ ^[0-9]+$ ]] || (($1 >= ${#SKILLS[@]})); then
        echo "error: array task $1: expected 0-$((${#SKILLS[@]} - 1))" >&2
        exit 2
    fi
}

selected="${SLURM_ARRAY_TASK_ID:-${ZM_TASK:-}}"

if ((dry_run)); then
    if [[ -n "$selected" ]]; then
        check_task "$selected"
        tasks=("$selected")
    else
        tasks=("${!SKILLS[@]}")
    fi
    echo "# dry run: data $data_root, runs under $out_root/policies, device $device, arch $arch"
    trained=()
    for task in "${tasks[@]}"; do
        status=0
        train_command "$task" || status=$?
        if ((status == 0)); then
            echo "task $task: $(quoted "${cmd[@]}")"
        fi
        if ((status == 0 || status == 3)); then
            trained+=("${SKILLS[$task]}")
        fi
    done
    echo "# then evaluate each trained skill in the sim:"
    for skill in ${trained[@]+"${trained[@]}"}; do
        eval_command "$skill"
    done
    exit 0
fi

if [[ -z "$selected" ]]; then
    echo "error: no array task: submit with sbatch (SLURM_ARRAY_TASK_ID), set ZM_TASK, or use --dry-run" >&2
    exit 2
fi
check_task "$selected"
status=0
train_command "$selected" || status=$?
if ((status == 3)); then
    echo "evaluate with: $(eval_command "${SKILLS[$selected]}")"
fi
if ((status != 0)); then
    exit 0
fi
mkdir -p "$(dirname "$(run_dir "${SKILLS[$selected]}")")"
echo "task $selected on ${SLURMD_NODENAME:-$(hostname)}: $(quoted "${cmd[@]}")"
"${cmd[@]}"
echo "evaluate with: $(eval_command "${SKILLS[$selected]}")"
