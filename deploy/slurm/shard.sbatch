#!/usr/bin/env bash
# One shard of a freightsense batch as a Slurm array task. Submit with
# deploy/slurm/submit.sh, which also queues the merge after the last task.
#
# Environment (exported by submit.sh): FREIGHTSENSE (the binary), INPUT (a
# recording or frame folder on shared storage), OUT (a shared folder),
# ARGS (the subcommand and its flags, one string).
#SBATCH --job-name=freightsense-shard
#SBATCH --cpus-per-task=1
#SBATCH --output=%x-%A_%a.log
set -euo pipefail
k=$SLURM_ARRAY_TASK_ID
n=$SLURM_ARRAY_TASK_COUNT
flag=--mcap
[[ -d $INPUT ]] && flag=--frames
base="$OUT/$(printf '%s' "$INPUT" | sed 's|^/||; s|/*$||; s|/|_|g').$k.jsonl"
# shellcheck disable=SC2086 # ARGS is a word list on purpose
"$FREIGHTSENSE" --threads "${SLURM_CPUS_PER_TASK:-1}" $ARGS "$flag" "$INPUT" \
  --shard "$k/$n" --shard-report "$base.shard.json" > "$base" || [[ $? == 1 ]]
