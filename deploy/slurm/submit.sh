#!/usr/bin/env bash
# Submits a freightsense batch as a Slurm job array of N shards and a merge
# that runs when every shard has ended:
#
#   deploy/slurm/submit.sh N OUT INPUT SUBCOMMAND [ARGS...]
#
# OUT and INPUT must be on storage every node sees. The array's tasks are
# numbered 1..N, the shard numbers of `--shard K/N`. The merge writes
# OUT/merged.jsonl (a frame's failure is an error record there, and the
# merge job's exit status is 1).
set -euo pipefail
if [[ $# -lt 4 ]]; then
  echo "usage: $0 N OUT INPUT SUBCOMMAND [ARGS...]" >&2
  exit 2
fi
n=$1 out=$2 input=$3
shift 3
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
# ARGS: the arguments shell-quoted, so shard.sbatch gets each word as given.
export FREIGHTSENSE=${FREIGHTSENSE:-$(command -v freightsense)} INPUT=$input OUT=$out ARGS=$(printf '%q ' "$@")
array=$(sbatch --parsable --array="1-$n" --export=ALL "$here/shard.sbatch")
outputs=$(for k in $(seq 1 "$n"); do printf '%q ' "$out/$(printf '%s' "$input" | sed 's|^/||; s|/*$||; s|/|_|g').$k.jsonl"; done)
sbatch --parsable --dependency="afterany:$array" --job-name=freightsense-merge --output="$out/merge.log" \
  --wrap="$(printf '%q' "$FREIGHTSENSE") merge $outputs > $(printf '%q' "$out/merged.jsonl")"
