#!/usr/bin/env bash
# Shards a batch over GNU Parallel (one machine, or several over ssh) and
# merges the shards into the unsharded run's JSON Lines.
#
#   deploy/parallel/run.sh [-n SHARDS] [-j JOBS] [-o OUT] [-S HOSTS] [-p] -- SUBCOMMAND [ARGS...] -- INPUT...
#
# Each INPUT (a recording F.mcap, or a frame folder) is cut into SHARDS
# time ranges (default: JOBS); every (input, shard) is one `freightsense`
# process on one thread. OUT (default ./shards) gets each shard's output
# OUT/<input path, / as _>.<k>.jsonl with its report beside it, then OUT/merged.jsonl
# (and with -p OUT/merged.parquet) from `freightsense merge`.
# -S HOSTS: GNU Parallel's --sshlogin list (for example `4/node1,4/node2`):
# the hosts run the same freightsense at the same path and see INPUT and
# OUT at the same paths (shared storage).
# FREIGHTSENSE: the binary (default: freightsense on PATH).
set -euo pipefail

bin=${FREIGHTSENSE:-freightsense}
jobs=$(nproc)
shards=""
out=shards
hosts=""
parquet=0
while getopts "n:j:o:S:p" opt; do
  case $opt in
    n) shards=$OPTARG ;;
    j) jobs=$OPTARG ;;
    o) out=$OPTARG ;;
    S) hosts=$OPTARG ;;
    p) parquet=1 ;;
    *) echo "usage: $0 [-n SHARDS] [-j JOBS] [-o OUT] [-S HOSTS] [-p] -- SUBCOMMAND [ARGS...] -- INPUT..." >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[[ ${1:-} == -- ]] && shift
args=()
while [[ $# -gt 0 && $1 != -- ]]; do args+=("$1"); shift; done
[[ ${1:-} == -- ]] && shift
inputs=("$@")
if [[ ${#args[@]} -eq 0 || ${#inputs[@]} -eq 0 ]]; then
  echo "$0: give -- SUBCOMMAND [ARGS...] -- INPUT..." >&2
  exit 2
fi
shards=${shards:-$jobs}
if [[ -n $hosts ]]; then
  # Remote jobs start in the remote home: every path absolute.
  out=$(realpath -m "$out")
  for i in "${!inputs[@]}"; do inputs[i]=$(realpath -m "${inputs[i]}"); done
  [[ $bin == */* ]] && bin=$(realpath -m "$bin")
fi
command -v parallel > /dev/null || { echo "$0: GNU Parallel is not installed (apt install parallel)" >&2; exit 2; }
mkdir -p "$out"

# An input's outputs are named after its whole path (a/b/rec.mcap → a_b_rec.mcap), so two
# recordings of one name in two folders do not collide.
outname() { printf '%s' "$1" | sed 's|^/||; s|/*$||; s|/|_|g'; }
export -f outname

# One job a (input, shard): a folder is read with --frames, a file with --mcap.
job() {
  local input=$1 k=$2 n=$3 out=$4 bin=$5
  shift 5
  local name flag
  name=$(outname "$input")
  flag=--mcap
  [[ -d $input ]] && flag=--frames
  local base="$out/$name.$k.jsonl"
  "$bin" --threads 1 "$@" "$flag" "$input" --shard "$k/$n" --shard-report "$base.shard.json" > "$base"
}
export -f job

ssh=()
[[ -n $hosts ]] && ssh=(--sshlogin "$hosts" --env job --env outname)
# ${a[@]+"${a[@]}"}: an empty array under `set -u` on bash before 4.4.
# A frame that fails exits 1 and is an error record in its shard: the merge
# reports it, so the shards' own exit status is not a reason to stop here.
# -q: each word reaches the job as it is here (paths and arguments with spaces or $).
parallel -q --jobs "$jobs" ${ssh[@]+"${ssh[@]}"} --halt never \
  job {1} {2} "$shards" "$out" "$bin" "${args[@]}" ::: "${inputs[@]}" ::: $(seq 1 "$shards") || true

# The outputs in input order, each input's shards in shard order.
outputs=()
for input in "${inputs[@]}"; do
  for k in $(seq 1 "$shards"); do outputs+=("$out/$(outname "$input").$k.jsonl"); done
done
table=()
[[ $parquet == 1 ]] && table=(--out-parquet "$out/merged.parquet")
"$bin" merge ${table[@]+"${table[@]}"} "${outputs[@]}" > "$out/merged.jsonl"
