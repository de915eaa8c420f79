#!/usr/bin/env bash
# N seeds of one configuration as N train.py processes sharing one GPU, all stopping at one
# deadline. Seed 0 starts alone and compiles; the others start once its training
# program is in the compilation cache (same program: the seed is data, not code), so they load it
# instead of compiling again, and every process trains until the same deadline. The processes
# share the card's throughput (measured: each at a third of one process's speed), so this saves
# compilation, not training time.
# Usage: bash bench/gpu_seeds.sh OUT_DIR RUN_DIR N_SEEDS DEADLINE_MIN [train.py flags...]
#   -> RUN_DIR/seedK (run directories, kept for evaluate.py, with train_stderr.txt),
#      OUT_DIR/seedK.tar of each (< 16 MiB, without the resumable checkpoint), OUT_DIR/machine.txt
set -u
out=${1:?usage: bench/gpu_seeds.sh OUT_DIR RUN_DIR N_SEEDS DEADLINE_MIN [train.py flags...]}
run=${2:?RUN_DIR}
n=${3:?N_SEEDS}
deadline_min=${4:?DEADLINE_MIN}
shift 4
for ((s = 0; s < n; s++)); do  # never replace an earlier run's files
  if [ -n "$(ls -A "$run/seed$s" 2>/dev/null)" ]; then
    echo "error: $run/seed$s exists and is not empty; choose another RUN_DIR" >&2; exit 2
  fi
done
mkdir -p "$out" "$run"
export PYTHONUNBUFFERED=1
# each process takes a share of the GPU's memory instead of JAX's default 75 %
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$(python3 -c "print(round(0.9 / $n, 3))")}
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/runs/jax-cache}
source "$(dirname "$0")/machine_info.sh"
machine_info "$out/machine.txt"
t0=$(date +%s)
start() {  # start SEED: one train.py process that stops at the common deadline
  local seed=$1 left; shift
  left=$(python3 -c "print(round($deadline_min - ($(date +%s) - $t0) / 60, 2))")
  echo "seed $seed starts at $(( $(date +%s) - t0 )) s with --time-limit $left" >&2
  python3 train.py --out-dir "$run/seed$seed" --quiet --seed "$seed" --n-seeds 1 \
    --time-limit "$left" "$@" 2> "$out/seed${seed}.log" &
}
start 0 "$@"
first=$!
until grep -q "compiled the" "$out/seed0.log" 2>/dev/null || ! kill -0 $first 2>/dev/null; do sleep 2; done
for ((s = 1; s < n; s++)); do start $s "$@"; done
wait
echo "all seeds done at $(( $(date +%s) - t0 )) s" >&2
for ((s = 0; s < n; s++)); do
  d=$run/seed$s
  mkdir -p "$d"; mv "$out/seed$s.log" "$d/train_stderr.txt"
  tar -cf "$out/seed$s.tar" -C "$d" --exclude checkpoint .
  grep -h "compiled the\|stopped\|error" "$d/train_stderr.txt" | sed "s/^/seed $s: /"
  [ -f "$d/metrics.jsonl" ] && echo "seed $s: $(tail -1 "$d/metrics.jsonl")"
done
exit 0
