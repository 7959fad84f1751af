#!/usr/bin/env bash
# One shard of a freightsense batch as a Slurm array task. Submit with
# deploy/slurm/submit.sh, which also queues the merge after the last task.
#
# Environment (exported by submit.sh): FREIGHTSENSE (the binary), INPUT (a
# recording or frame folder on shared storage), OUT (a shared folder),
# ARGS (the subcommand and its flags, shell-quoted).
#SBATCH --job-name=freightsense-shard
#SBATCH --cpus-per-task=1
#SBATCH --output=%x-%A_%a.log
set -euo pipefail
k=$SLURM_ARRAY_TASK_ID
n=$SLURM_ARRAY_TASK_COUNT
flag=--mcap
[[ -d $INPUT ]] && flag=--frames
base="$OUT/$(printf '%s' "$INPUT" | sed 's|^/||; s|/*$||; s|/|_|g').$k.jsonl"
# ARGS is shell-quoted by submit.sh (printf %q): eval gives back each word as given.
eval "args=($ARGS)"
"$FREIGHTSENSE" --threads "${SLURM_CPUS_PER_TASK:-1}" ${args[@]+"${args[@]}"} "$flag" "$INPUT" \
  --shard "$k/$n" --shard-report "$base.shard.json" > "$base" || [[ $? == 1 ]]
