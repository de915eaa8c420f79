#!/usr/bin/env bash
# All GPU figures of docs/PERFORMANCE.md, in parts of under 10 minutes each on one H100/H200.
# Usage: bash bench/gpu_suite.sh OUT_DIR a|b|c|p|q|t|n|k|l -> one JSONL file per bench (+ the heuristic's results)
#   a: environment, bf16 learner and acting, heuristic on the protocol; b: fp32 learner, training step;
#   c: the 64 x 64 variant (learner alone and 3 vmapped seeds, acting, environment), heuristic at 224;
#   p: profiles of the `fast` preset: its update alone (per kernel) and its whole training step
#      (per part: act, env_step/physics, env_step/heightmap, replay, update; 2 iterations traced)
#   q: the thesis-size update (224 x 224, batch 15) profiled per kernel; the `fast` update with the
#      joint s/s' forward (its batch-128 line is part n's)
#   t: the default configuration's (thesis preset: 1 scene, 1 update of batch 15, 224 x 224, float32)
#      training iteration, timed and profiled per part (act, env_step/physics, env_step/heightmap,
#      replay, update; 5 iterations traced): where a 40,000-iteration run's time goes
#   n: the `fast` update (batch 32) as it is and with 9dab110's instance-norm backward (two full-size
#      reductions per activation instead of four; reverted for now: a `git archive` of that commit),
#      each in its own process; then batch 128 (what a larger batch costs against more updates);
#      NORM_TWO_TREE=DIR takes 9dab110's tree from DIR instead of `git archive`
#   k: the `fast` chunk's cold compile, traced (where the compiler's host time goes), as it is, with
#      --pad-acting (acting with the update's convolution shapes), with that and
#      --joint-next-forward, and with both under XLA's autotuning level 2 (timing on initialised
#      data without level 4's correctness checks): four processes with no compilation cache
#      compiling side by side, then each timed alone (bench/train_speed.py --barrier)
#   l: the environment at batch 1 and 4096 with MJX's own solver loops and as it is (on a GPU the
#      solver's loops masked, no control flow: EnvConfig.solver_without_control_flow), then batch 1
#      with XLA's command buffers (CUDA graphs) off, with them extended to while loops and
#      conditionals, and with one solver iteration (a diagnostic of where a launch-bound push
#      spends its time, not a default)
set -u
out=${1:?usage: bench/gpu_suite.sh OUT_DIR a|b|c|p|q|t|n|k|l}
part=${2:?usage: bench/gpu_suite.sh OUT_DIR a|b|c|p|q|t|n|k|l}
case "$part" in a|b|c|p|q|t|n|k|l) ;; *) echo "bench/gpu_suite.sh: unknown part '$part' (a|b|c|p|q|t|n|k|l)" >&2; exit 2 ;; esac
mkdir -p "$out"
export PYTHONUNBUFFERED=1
run() {  # run LIMIT_S NAME CMD...: a bench that overruns its limit is stopped, the rest still run
  local limit=$1 name=$2; shift 2
  echo "== $name: $*" >&2
  timeout "$limit" "$@" 2>>"$out/stderr.log" | tee "$out/$name.jsonl"
}
heuristic() {
  echo "== heuristic on the protocol" >&2
  timeout 110 python3 evaluate.py --policy heuristic --out /tmp/heuristic-eval --force >>"$out/stderr.log" 2>&1
  cp /tmp/heuristic-eval/results.json "$out/heuristic_results.json" 2>/dev/null
  cp /tmp/heuristic-eval/results.md "$out/heuristic_results.md" 2>/dev/null
}
if [ "$part" = k ]; then
  rm -rf /tmp/compile-barrier; mkdir -p /tmp/compile-barrier
  common=(--preset fast --n-envs 16 --updates 2 --dtype bfloat16 --chunk 20 --timed-chunks 3
          --barrier /tmp/compile-barrier:4)
  for v in as_is pad pad_joint pad_joint_autotune2; do
    flags=(); xla=""
    case $v in pad) flags=(--pad-acting) ;; pad_joint) flags=(--pad-acting --joint-next-forward) ;;
      pad_joint_autotune2) flags=(--pad-acting --joint-next-forward); xla=--xla_gpu_autotune_level=2 ;; esac
    # a process that fails counts as compiled, so that the others do not wait for it
    (set -o pipefail; run 480 "train_fast_compile_$v" env -u JAX_COMPILATION_CACHE_DIR XLA_FLAGS="$xla" python3 bench/train_speed.py \
       "${common[@]}" "${flags[@]}" --profile-compile "/tmp/compile-profile-$v" \
       || touch "/tmp/compile-barrier/compiled.failed-$v") &
  done
  wait
  exit 0
fi
if [ "$part" = l ]; then
  run 150 env_latency_mjx_solver python3 bench/env_speed.py --batches 1,4096 --set solver_without_control_flow=false
  run 150 env_latency python3 bench/env_speed.py --batches 1,4096
  run 60 env_latency_graphs_off env XLA_FLAGS=--xla_gpu_enable_command_buffer= python3 bench/env_speed.py --batches 1
  run 60 env_latency_graphs_loops env XLA_FLAGS=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE \
    python3 bench/env_speed.py --batches 1
  run 60 env_latency_solver1 python3 bench/env_speed.py --batches 1 --set solver_iterations=1 --set ls_iterations=1
  exit 0
fi
if [ "$part" = t ]; then
  run 400 train_thesis_profile python3 bench/train_speed.py --preset thesis --n-envs 1 --updates 1 \
    --dtype float32 --chunk 20 --profile /tmp/profile-train-thesis --profile-iterations 5
  exit 0
fi
if [ "$part" = n ]; then
  # 9dab110's tree: NORM_TWO_TREE if given (e.g. `git archive 9dab110 | tar -x -C DIR`, carried
  # to a machine whose copy of the checkout has no git history), else from this checkout's history
  if [ -n "${NORM_TWO_TREE:-}" ]; then
    two=$NORM_TWO_TREE
  else
    two=/tmp/mjxsort-9dab110; rm -rf "$two"; mkdir -p "$two" && git archive 9dab110 | tar -x -C "$two"
  fi
  [ -f "$two/bench/learner_speed.py" ] || { echo "bench/gpu_suite.sh n: no 9dab110 tree in $two" >&2; exit 2; }
  fast_update=(--size 64 --dtypes bfloat16 --act "")
  run 200 learner_64_b32_norm_four python3 bench/learner_speed.py "${fast_update[@]}" --batches 32
  run 200 learner_64_b32_norm_two env PYTHONPATH="$two:${PYTHONPATH:-}" python3 "$two/bench/learner_speed.py" \
    "${fast_update[@]}" --batches 32
  run 170 learner_64_b128 python3 bench/learner_speed.py "${fast_update[@]}" --batches 128
  exit 0
fi
if [ "$part" = p ]; then
  run 170 learner_64_profile python3 bench/learner_speed.py --size 64 --batches 32 --dtypes bfloat16 --act 16 \
    --profile /tmp/profile-learner-64
  run 300 train_fast_profile python3 bench/train_speed.py --preset fast --n-envs 16 --updates 4 --dtype bfloat16 \
    --chunk 20 --profile /tmp/profile-train-fast
  exit 0
fi
if [ "$part" = q ]; then
  run 250 learner_224_profile python3 bench/learner_speed.py --batches 15 --dtypes bfloat16 --act "" \
    --profile /tmp/profile-learner-224
  run 170 learner_64_joint python3 bench/learner_speed.py --size 64 --batches 32 --dtypes bfloat16 --act "" \
    --next-forward joint
  exit 0
fi
if [ "$part" = c ]; then
  run 240 learner_64 python3 bench/learner_speed.py --size 64 --batches 32 --dtypes bfloat16 --seeds 1,3 --act 96
  run 90 env_64 python3 bench/env_speed.py --size 64 --batches 1,96
  heuristic
  exit 0
fi
if [ "$part" = b ]; then
  run 160 learner_f32 python3 bench/learner_speed.py --batches 15 --dtypes float32 --act 256
  run 400 train python3 bench/train_speed.py --n-envs 16 --dtype bfloat16 --chunk 20 --breakdown
  exit 0
fi
run 150 env python3 bench/env_speed.py --batches 1,1024,4096 --split-batch 4096
run 300 learner_bf16 python3 bench/learner_speed.py --batches 15,64,256 --dtypes bfloat16 --act 1024
heuristic
exit 0
