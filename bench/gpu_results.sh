#!/usr/bin/env bash
# The GPU runs behind docs/RESULTS.md, each part one command of under 10 minutes on one H100/H200.
# Usage: bash bench/gpu_results.sh OUT_DIR train [train.py flags, e.g. --preset fast --gamma 0.99] -> OUT_DIR/run.tar
#        bash bench/gpu_results.sh OUT_DIR eval RUN_DIR [evaluate.py flags...] -> OUT_DIR/eval.tar.gz
set -u
out=${1:?usage: bench/gpu_results.sh OUT_DIR train|eval ...}
part=${2:?usage: bench/gpu_results.sh OUT_DIR train|eval ...}
shift 2
mkdir -p "$out"
export PYTHONUNBUFFERED=1
{ nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; date -u +%FT%TZ;
  python3 -c "import jax, flax; print('jax', jax.__version__, 'flax', flax.__version__)"; } > "$out/machine.txt" 2>&1
if [ "$part" = train ]; then
  run=/tmp/run
  rm -rf "$run"
  # 8.3 minutes for the run; the last chunk and its checkpoint finish inside the 9-minute goal
  timeout 570 python3 train.py --out-dir "$run" --quiet --time-limit 8.3 "$@" 2> "$out/train_stderr.txt"
  echo "train.py exit $?" >> "$out/train_stderr.txt"
  tar -cf "$out/run.tar" -C "$run" --exclude checkpoint . 2>> "$out/train_stderr.txt"
  cp "$run/metrics.jsonl" "$out/" 2>/dev/null
elif [ "$part" = eval ]; then
  policy=${1:?eval needs RUN_DIR}; shift
  timeout 560 python3 evaluate.py --policy "$policy" --out /tmp/eval --force "$@" 2> "$out/eval_stderr.txt"
  echo "evaluate.py exit $?" >> "$out/eval_stderr.txt"
  tar -czf "$out/eval.tar.gz" -C /tmp/eval . 2>> "$out/eval_stderr.txt"
  cp /tmp/eval/results.md "$out/" 2>/dev/null
fi
exit 0
