#!/usr/bin/env bash
# The paper's full sweep as a Slurm array job: each array task runs one deterministic shard
# (`--shard i/n`) into its own directory; a dependent job merges the shards and reports.
#
# One command submits both (run it from anywhere, on a node that has the project on a shared
# file system and scripts/setup already run):
#
#   scripts/slurm_sweep.sh submit 20        # 20 shards + the dependent merge job
#
# or by hand, the same two jobs:
#
#   sbatch --array=0-19 scripts/slurm_sweep.sh
#   sbatch --dependency=afterok:<jobid> --export=ALL,MERGE=1,SHARDS=20 scripts/slurm_sweep.sh
#
# (`--export=ALL,...`: a bare `--export=MERGE=1,...` exports only those variables, so OUT,
# PLANNERS and PATH would be lost in the merge job.)
#
# Environment: OUT (default <project>/out/slurm), PLANNERS (default "pas mpcformer-physics
# mpcformer"), EPISODES (default 100), GRID (extra sweep flags for a v/c x aggressive-share
# grid instead of the scenario's cases, e.g. GRID="--vc 0.2:1.0:0.1 --aggressive-share
# 0,0.25,0.5,0.75,1"; every shard gets the same flags, and --shard splits the grid's jobs),
# MPCFORMER_ROOT (the project; found by itself, see below).
#SBATCH --job-name=mpcformer-sweep
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
set -euo pipefail

# sbatch runs a copy of this script from slurmd's spool directory, so "$0" does not say where
# the project is. In order: MPCFORMER_ROOT; the script path Slurm recorded for the job; the
# submit directory; this file's own location (direct runs).
project_root() {
  if [[ -n ${MPCFORMER_ROOT:-} ]]; then
    echo "$MPCFORMER_ROOT"
    return
  fi
  if [[ -n ${SLURM_JOB_ID:-} ]] && command -v scontrol >/dev/null 2>&1; then
    local cmd
    cmd=$(scontrol show job "${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}" 2>/dev/null | sed -n 's/^ *Command=\([^ ]*\).*/\1/p' | head -n 1)
    if [[ -n $cmd && -f $cmd ]]; then
      (cd "$(dirname "$cmd")/.." && pwd)
      return
    fi
  fi
  if [[ -n ${SLURM_SUBMIT_DIR:-} ]]; then
    local d=$SLURM_SUBMIT_DIR
    while [[ $d != / ]]; do
      if [[ -f $d/scripts/slurm_sweep.sh && -f $d/Cargo.toml ]]; then
        echo "$d"
        return
      fi
      d=$(dirname "$d")
    done
  fi
  (cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
}

root=$(project_root)
bin="$root/target/release/mpcformer"
if [[ ! -x $bin ]]; then
  echo "slurm_sweep: $bin not found: the project root was taken to be $root; run scripts/setup there or set MPCFORMER_ROOT" >&2
  exit 1
fi
export MPCFORMER_VENV=${MPCFORMER_VENV:-$root/.venv}
out=${OUT:-$root/out/slurm}

if [[ ${1:-} == submit ]]; then
  shards=${2:?usage: scripts/slurm_sweep.sh submit SHARDS}
  # Absolute paths, so that both jobs agree whatever directory they start in.
  mkdir -p "$out"
  export OUT=$(cd "$out" && pwd) MPCFORMER_ROOT=$root
  array=$(sbatch --parsable --export=ALL --array="0-$((shards - 1))" "$root/scripts/slurm_sweep.sh")
  array=${array%%;*}
  merge=$(sbatch --parsable --export=ALL,MERGE=1,SHARDS="$shards" --dependency="afterok:$array" "$root/scripts/slurm_sweep.sh")
  echo "submitted: shards job $array ($shards tasks), merge job ${merge%%;*}; results in $OUT/merged"
  exit 0
fi

if [[ -n ${MERGE:-} ]]; then
  shards=${SHARDS:?set SHARDS to the array size}
  inputs=()
  for ((i = 0; i < shards; i++)); do
    f="$out/shard_$i/episodes.jsonl"
    if [[ ! -f $f ]]; then
      echo "slurm_sweep: merge: $f is missing (OUT=$out; did the array job use the same OUT? submit the merge with --export=ALL,...)" >&2
      exit 1
    fi
    inputs+=("$f")
  done
  mkdir -p "$out/merged"
  "$bin" merge --out "$out/merged/episodes.jsonl" "${inputs[@]}"
  "$bin" report "$out/merged"
  exit 0
fi

i=${SLURM_ARRAY_TASK_ID:?run as an array job (sbatch --array=...) or as: scripts/slurm_sweep.sh submit SHARDS}
n=${SLURM_ARRAY_TASK_COUNT:?run as an array job}
read -r -a planners <<< "${PLANNERS:-pas mpcformer-physics mpcformer}"
read -r -a grid <<< "${GRID:-}"
"$bin" sweep "$root/scenarios/offramp.toml" --planner "${planners[@]}" --episodes "${EPISODES:-100}" \
  ${grid[@]+"${grid[@]}"} --workers "${SLURM_CPUS_PER_TASK:-1}" --shard "$i/$n" --out "$out/shard_$i"
