#!/usr/bin/env bash
# The paper's full sweep as a Slurm array job: each array task runs one deterministic shard
# (`--shard i/n`) into its own directory; a dependent job merges and reports.
#
#   sbatch --array=0-19 scripts/slurm_sweep.sh            # 20 shards
#   sbatch --dependency=afterok:<jobid> --export=MERGE=1,SHARDS=20 scripts/slurm_sweep.sh
#
# Environment: OUT (default out/slurm), PLANNERS (default "pas mpcformer-physics mpcformer"),
# EPISODES (default 100). Run scripts/setup once on a shared file system first.
#SBATCH --job-name=mpcformer-sweep
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/mpcformer"
export MPCFORMER_VENV="$root/.venv"
out=${OUT:-$root/out/slurm}
if [[ -n ${MERGE:-} ]]; then
  shards=${SHARDS:?set SHARDS to the array size}
  inputs=()
  for ((i = 0; i < shards; i++)); do inputs+=("$out/shard_$i/episodes.jsonl"); done
  mkdir -p "$out/merged"
  "$bin" merge --out "$out/merged/episodes.jsonl" "${inputs[@]}"
  "$bin" report "$out/merged"
  exit 0
fi
i=${SLURM_ARRAY_TASK_ID:?run as an array job}
n=${SLURM_ARRAY_TASK_COUNT:?run as an array job}
read -r -a planners <<< "${PLANNERS:-pas mpcformer-physics mpcformer}"
"$bin" sweep "$root/scenarios/offramp.toml" --planner "${planners[@]}" --episodes "${EPISODES:-100}" \
  --workers "${SLURM_CPUS_PER_TASK:-1}" --shard "$i/$n" --out "$out/shard_$i"
