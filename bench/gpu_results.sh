#!/usr/bin/env bash
# The GPU runs behind docs/RESULTS.md, each part one command of under 10 minutes on one H100/H200.
# Usage: bash bench/gpu_results.sh OUT_DIR train [train.py flags, e.g. --preset fast --gamma 0.99]
#          -> OUT_DIR/run.tar, or one seedN.tar per seed of an --n-seeds run (each file < 16 MiB)
#        bash bench/gpu_results.sh OUT_DIR eval RUN_DIR [evaluate.py flags...] -> OUT_DIR/eval.tar.gz
set -u
out=${1:?usage: bench/gpu_results.sh OUT_DIR train|eval ...}
part=${2:?usage: bench/gpu_results.sh OUT_DIR train|eval ...}
shift 2
mkdir -p "$out"
export PYTHONUNBUFFERED=1
source "$(dirname "$0")/machine_info.sh"
machine_info "$out/machine.txt"
if [ "$part" = train ]; then
  run=/tmp/run
  rm -rf "$run"
  # --time-limit stops before a chunk that would end past 8.5 minutes: the checkpoint and the
  # pictures finish inside the 9-minute goal
  timeout 580 python3 train.py --out-dir "$run" --quiet --time-limit 8.5 "$@" 2> "$out/train_stderr.txt"
  echo "train.py exit $?" >> "$out/train_stderr.txt"
  if ls -d "$run"/seed* > /dev/null 2>&1; then
    for d in "$run"/seed*; do tar -cf "$out/$(basename "$d").tar" -C "$d" . 2>> "$out/train_stderr.txt"; done
    cp "$run/config.json" "$out/"; cp "$run/learning_curve.png" "$out/" 2>/dev/null
  else
    tar -cf "$out/run.tar" -C "$run" --exclude checkpoint . 2>> "$out/train_stderr.txt"
  fi
  cp "$run/metrics.jsonl" "$out/" 2>/dev/null
  for f in "$run"/metrics.jsonl "$run"/seed*/metrics.jsonl; do [ -f "$f" ] && echo "$f: $(tail -1 "$f")"; done
elif [ "$part" = eval ]; then
  policy=${1:?eval needs RUN_DIR}; shift
  timeout 560 python3 evaluate.py --policy "$policy" --out /tmp/eval --force "$@" 2> "$out/eval_stderr.txt"
  echo "evaluate.py exit $?" >> "$out/eval_stderr.txt"
  tar -czf "$out/eval.tar.gz" -C /tmp/eval . 2>> "$out/eval_stderr.txt"
  cp /tmp/eval/results.md "$out/" 2>/dev/null
fi
exit 0
