#!/usr/bin/env bash
# The GPU runs behind docs/RESULTS.md, each part one command of under 10 minutes on one H100/H200.
# Usage: bash bench/gpu_results.sh OUT_DIR train [train.py flags, e.g. --preset fast --gamma 0.99]
#          -> OUT_DIR/run.tar, or one seedN.tar per seed of an --n-seeds run (each file < 16 MiB),
#          and with --snapshot-interval the snapshots in snapshots1.tar, snapshots2.tar, ...
#        bash bench/gpu_results.sh OUT_DIR resume ITERATIONS -> the run an earlier `train` left on
#          this machine (/tmp/run; its checkpoint holds the replay buffer, too large to move to
#          another) continued to ITERATIONS or for 8.5 minutes, whichever comes first, back as
#          `train` does, with only the snapshots not sent back before
#        bash bench/gpu_results.sh OUT_DIR eval RUN_DIR [evaluate.py flags...] -> OUT_DIR/eval.tar.gz
#        bash bench/gpu_results.sh OUT_DIR train-eval MINUTES [train.py flags] [-- evaluate.py flags]
#          -> both of the above in one command: training stops by MINUTES (at most 6, so that the
#          protocol evaluation with adaptation, ~2.5 minutes on an H100 for 64 x 64, fits the same
#          10-minute command); flags after "--" go to evaluate.py (e.g. the test step). With the
#          `fast` chunk's cold compile at ~4 minutes this leaves the training ~100 s (300
#          iterations at 5.5, an H200): to train longer, run `train` and `eval` as two commands
#        Runs from any directory (train.py and evaluate.py from the repository root).
#        PACK_AUTOTUNE=1 adds OUT_DIR/autotune.tar.gz after train/resume (bench/xla_autotune_pack.py).
#        TRAIN_MINUTES=M gives train/resume M minutes instead of 8.5 (a command that must fit the
#          device time a session has left; the iteration and compile figures stay comparable).
set -u
out=${1:?usage: bench/gpu_results.sh OUT_DIR train|resume|eval|train-eval ...}
part=${2:?usage: bench/gpu_results.sh OUT_DIR train|resume|eval|train-eval ...}
shift 2
mkdir -p "$out"
out=$(cd "$out" && pwd)
# from anywhere: the script runs train.py / evaluate.py from the repository root (relative paths
# in the flags passed on are taken from there; OUT_DIR and RUN_DIR from where it was called)
if [ "$part" = eval ] && [ -d "${1:-}" ]; then policy_dir=$(cd "$1" && pwd); shift; set -- "$policy_dir" "$@"; fi
cd "$(dirname "$0")/.." || exit 2
export PYTHONUNBUFFERED=1
source bench/machine_info.sh
machine_info "$out/machine.txt"
minutes=${TRAIN_MINUTES:-8.5}
eval_flags=()
if [ "$part" = train-eval ]; then
  minutes=${1:?train-eval needs MINUTES}; shift
  train_flags=()
  while [ $# -gt 0 ] && [ "$1" != -- ]; do train_flags+=("$1"); shift; done
  [ $# -gt 0 ] && shift  # the "--"
  eval_flags=("$@")
  set -- "${train_flags[@]}"
fi
if [ "$part" != eval ]; then
  awk "BEGIN {exit !(\"$minutes\" ~ /^[0-9]*[.]?[0-9]+$/ && \"$minutes\" + 0 > 0)}" ||
    { echo "bench/gpu_results.sh: the training minutes (TRAIN_MINUTES, or train-eval's MINUTES) must be a positive number, got '$minutes'" >&2; exit 2; }
fi
run=/tmp/run
sent=/tmp/run.snapshots-sent  # the snapshot directories already packed, one per line
if [ "$part" = train ] || [ "$part" = train-eval ] || [ "$part" = resume ]; then
  # --time-limit stops before a chunk that would end past the limit (8.5 minutes: the checkpoint
  # and the pictures finish inside the 9-minute goal)
  if [ "$part" = resume ]; then
    iterations=${1:?resume needs ITERATIONS}
    [ -d "$run/checkpoint" ] || { echo "resume: no run in $run on this machine; run train first" >&2; exit 2; }
    run_flags=(--resume "$run" --iterations "$iterations")
  else
    rm -rf "$run" "$sent"
    run_flags=(--out-dir "$run" "$@")
  fi
  timeout $(awk "BEGIN {print int($minutes * 60 + 70)}") python3 train.py --quiet --time-limit "$minutes" \
    "${run_flags[@]}" 2> "$out/train_stderr.txt"
  echo "train.py exit $?" >> "$out/train_stderr.txt"
  if ls -d "$run"/seed* > /dev/null 2>&1; then
    for d in "$run"/seed*; do
      tar -cf "$out/$(basename "$d").tar" -C "$d" --exclude snapshots . 2>> "$out/train_stderr.txt"
    done
    cp "$run/config.json" "$out/"; cp "$run/learning_curve.png" "$out/" 2>/dev/null
  else
    tar -cf "$out/run.tar" -C "$run" --exclude checkpoint --exclude snapshots . 2>> "$out/train_stderr.txt"
  fi
  # --snapshot-interval's policies (a few MB each at 64 x 64 and more) in tars of at most 15 MiB,
  # since no file over 16 MiB comes back: snapshots1.tar, snapshots2.tar, ... (paths kept)
  (cd "$run" && python3 - "$out" "$sent" 2>> "$out/train_stderr.txt" <<'PY'
import glob, os, subprocess, sys
sent = set(open(sys.argv[2]).read().split()) if os.path.exists(sys.argv[2]) else set()
packs, size = [[]], 0
for d in sorted(glob.glob("snapshots/*") + glob.glob("seed*/snapshots/*")):
  if d in sent:
    continue
  n = sum(os.path.getsize(os.path.join(d, f)) for f in os.listdir(d))
  if packs[-1] and size + n > 15 * 2**20:
    packs, size = packs + [[]], 0
  packs[-1].append(d); size += n
for i, pack in enumerate(p for p in packs if p):
  subprocess.run(["tar", "-cf", os.path.join(sys.argv[1], f"snapshots{i + 1}.tar"), *pack], check=True)
  with open(sys.argv[2], "a") as f:
    f.write("".join(d + "\n" for d in pack))
PY
  )
  cp "$run/metrics.jsonl" "$out/" 2>/dev/null
  # PACK_AUTOTUNE=1: XLA's autotuning results of this machine's compiles, to ship with the
  # package (mjxsort/data/xla_autotune/); off by default, the results come back as at most 8 files
  if [ "${PACK_AUTOTUNE:-0}" = 1 ]; then
    rm -f "$out/autotune.tar.gz"
    python3 bench/xla_autotune_pack.py pack "$out/autotune.tar.gz" >> "$out/train_stderr.txt" 2>&1
  fi
  for f in "$run"/metrics.jsonl "$run"/seed*/metrics.jsonl; do [ -f "$f" ] && echo "$f: $(tail -1 "$f")"; done
fi
if [ "$part" = eval ] || [ "$part" = train-eval ]; then
  if [ "$part" = eval ]; then
    policy=${1:?eval needs RUN_DIR}; shift
  else
    policy=/tmp/run; set -- "${eval_flags[@]}"
  fi
  limit=560
  [ "$part" = train-eval ] && limit=$((580 - SECONDS))  # what is left of one 10-minute command
  timeout "$limit" python3 evaluate.py --policy "$policy" --out /tmp/eval --force "$@" 2> "$out/eval_stderr.txt"
  echo "evaluate.py exit $?" >> "$out/eval_stderr.txt"
  tar -czf "$out/eval.tar.gz" -C /tmp/eval . 2>> "$out/eval_stderr.txt"
  cp /tmp/eval/results.md "$out/" 2>/dev/null
fi
exit 0
