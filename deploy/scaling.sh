#!/usr/bin/env bash
# Measures a sharded batch's throughput with 1 and 2 workers on this machine
# (GNU Parallel recipe, one thread a process) against the single process,
# and the constants deploy/simulate.py scales to N machines:
#
#   deploy/scaling.sh RECORDING.mcap REPEATS SUBCOMMAND [ARGS...]
#
# Prints one markdown row per repeat (runs alternated, so a machine's drift
# hits every variant alike), then the medians and the constants as JSON.
set -euo pipefail
mcap=$1 reps=$2
shift 2
bin=${FREIGHTSENSE:-freightsense}
here=$(cd "$(dirname "$0")" && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
secs() { local s; s=$(date +%s.%N); "$@" > /dev/null 2>&1 || true; echo "$(date +%s.%N) - $s" | bc; }
frames=$("$bin" --threads 1 "$@" --mcap "$mcap" 2> /dev/null | tee "$tmp/whole.jsonl" | wc -l)
single=() one=() two=() empty=() merge=()
echo "| repeat | single process s | 1 worker, 8 shards s | 2 workers, 8 shards s |"
echo "|---|---|---|---|"
for r in $(seq 1 "$reps"); do
  single+=("$(secs "$bin" --threads 1 "$@" --mcap "$mcap")")
  one+=("$(secs env FREIGHTSENSE="$bin" "$here/parallel/run.sh" -n 8 -j 1 -o "$tmp/one" -- "$@" -- "$mcap")")
  two+=("$(secs env FREIGHTSENSE="$bin" "$here/parallel/run.sh" -n 8 -j 2 -o "$tmp/two" -- "$@" -- "$mcap")")
  # A process that opens the recording and finds no frame in its window: the start-up cost.
  empty+=("$(secs "$bin" --threads 1 "$@" --mcap "$mcap" --start 1e9)")
  merge+=("$(secs "$bin" merge $(for k in $(seq 1 8); do echo "$tmp/two/$(printf '%s' "$mcap" | sed 's|^/||; s|/|_|g').$k.jsonl"; done))")
  echo "| $r | ${single[-1]} | ${one[-1]} | ${two[-1]} |"
done
cmp -s "$tmp/whole.jsonl" "$tmp/two/merged.jsonl" && same=true || same=false
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
python3 - "$(median "${single[@]}")" "$(median "${one[@]}")" "$(median "${two[@]}")" "$(median "${empty[@]}")" \
  "$(median "${merge[@]}")" "$frames" "$(stat -c %s "$mcap")" "$same" << 'PY'
import json, sys
single, one, two, empty, merge, frames, size = map(float, sys.argv[1:8])
print()
print(f"median: single {single:.2f} s, 1 worker {one:.2f} s, 2 workers {two:.2f} s; "
      f"2 workers / 1 worker {one / two:.2f}x, 2 workers / single process {single / two:.2f}x; "
      f"merged output equal to the single run: {sys.argv[8]}")
# A shard's start-up: the process and the recording's opening (the empty window), or, when
# larger, what 8 shards on one worker cost over the single process, each (the first frames'
# allocations and page faults, GNU Parallel's job start).
startup = max(empty, (one - single) / 8)
print(json.dumps({"frames": int(frames), "cpu_s_per_frame": single / frames, "bytes_per_frame": size / frames,
                  "startup_s": startup, "merge_s_per_line": merge / frames}))
PY
