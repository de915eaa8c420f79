#!/usr/bin/env bash
# All GPU figures of docs/PERFORMANCE.md, in two parts of under 10 minutes each on one H100/H200.
# Usage: bash bench/gpu_suite.sh OUT_DIR a|b   -> one JSONL file per bench (+ the heuristic's results)
#   a: environment, bf16 learner and acting, heuristic on the protocol; b: fp32 learner, training step
set -u
out=${1:?usage: bench/gpu_suite.sh OUT_DIR a|b}
part=${2:?usage: bench/gpu_suite.sh OUT_DIR a|b}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
run() {  # run LIMIT_S NAME CMD...: a bench that overruns its limit is stopped, the rest still run
  local limit=$1 name=$2; shift 2
  echo "== $name: $*" >&2
  timeout "$limit" "$@" 2>>"$out/stderr.log" | tee "$out/$name.jsonl"
}
if [ "$part" = b ]; then
  run 160 learner_f32 python3 bench/learner_speed.py --batches 15 --dtypes float32 --act 256
  run 400 train python3 bench/train_speed.py --n-envs 16 --dtype bfloat16 --chunk 20 --breakdown
  exit 0
fi
run 150 env python3 bench/env_speed.py --batches 1,1024,4096 --split-batch 4096
run 300 learner_bf16 python3 bench/learner_speed.py --batches 15,64,256 --dtypes bfloat16 --act 1024
echo "== heuristic on the protocol" >&2
timeout 80 python3 evaluate.py --policy heuristic --out /tmp/heuristic-eval --force >>"$out/stderr.log" 2>&1
cp /tmp/heuristic-eval/results.json "$out/heuristic_results.json" 2>/dev/null
cp /tmp/heuristic-eval/results.md "$out/heuristic_results.md" 2>/dev/null
exit 0
