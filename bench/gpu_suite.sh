#!/usr/bin/env bash
# All GPU figures of docs/PERFORMANCE.md, in parts of under 10 minutes each on one H100/H200.
# Usage: bash bench/gpu_suite.sh OUT_DIR a|b|c|p|q|t|n|o|w|k|m|l|x|g|r -> one JSONL file per bench (+ the heuristic's results)
#   a: environment, bf16 learner and acting, heuristic on the protocol; b: fp32 learner, training step;
#   c: the 64 x 64 variant (learner alone and 3 vmapped seeds, acting, environment), heuristic at 224;
#   p: profiles of the `fast` preset: its update alone (per kernel) and its whole training step
#      (per part: act, env_step/physics, env_step/heightmap, replay, update; 2 iterations traced)
#   q: the thesis-size update (224 x 224, batch 15) profiled per kernel; the `fast` update with the
#      joint s/s' forward (its batch-128 line is part n's)
#   t: the default configuration's (thesis preset: 1 scene, 1 update of batch 15, 224 x 224, float32)
#      training iteration, timed and profiled per part (act, env_step/physics, env_step/heightmap,
#      replay, update; 5 iterations traced): where a 40,000-iteration run's time goes. GRAPHS=off
#      turns XLA's command buffers off, whose kernels the profile cannot attribute to a part
#   n: the `fast` update at batch 32, then at batch 128 (what a larger batch costs against more
#      updates), each in its own process
#   o: the `fast` update (batch 32) with optax's per-array optimisers (as it is) and with both
#      optimisers on one flat parameter vector (AgentConfig.flatten_optimizer), each in its own
#      process and profiled (device operations and busy time per update)
#   w: the `fast` update (batch 32) and acting for 16 scenes with the nets' convolutions as cuDNN
#      convolutions (none: as it is), their 1x1 ones as matrix products (pointwise: 53 of each
#      forward's 80) and all of them (all; NetConfig.conv_as_matmul), which XLA can keep inside
#      its command buffers where a cuDNN call splits them; each in its own process and profiled
#      (device operations, busy time and span per update). W_VARIANTS: which (all three, ~3 x
#      200 s on a warm card). Part g's VARIANTS=pointwise / matmul_all / matmul_all_graph_loops
#      are the same in the training chunk
#   k: the `fast` chunk's cold compile, traced (where the compiler's host time goes), as it is, with
#      --pad-acting (acting with the update's convolution shapes), with that and
#      --joint-next-forward, and with both under XLA's autotuning level 2 (timing on initialised
#      data without level 4's correctness checks), and as it is with XLA's command buffers (CUDA
#      graphs) extended to while loops and conditionals (the chunk is loops within a loop, whose
#      bodies XLA otherwise launches kernel by kernel): five processes with no compilation cache
#      compiling side by side, each with a fifth of the card's memory, then each timed alone
#      (bench/train_speed.py --barrier)
#   m: the `fast` chunk's cold compile and iteration under XLA's autotuning levels 0, 1 and 2 (0:
#      no timing of candidates, XLA's heuristic choices; 1: timing on uninitialised buffers), and
#      level 2 without XLA's fusion autotuner (generic fusions keep the cost model's choice; the
#      ~9,000 candidate kernels XLA compiled at level 4 were presumably those), and level 2 with
#      matrix products left to cuBLAS instead of Triton GEMM kernels (--xla_gpu_enable_triton_gemm=false:
#      the chunk's 86 distinct dot_generals, bench/learner_cost.py --chunk fast, 43 of them the
#      environment step's and none the update's, are the other candidate source of those kernels,
#      each tried in many tilings), five processes side by side as in k
#   x: what XLA's autotuning results kept on disk give a compile (what results shipped in
#      mjxsort/data/xla_autotune give a fresh machine): the `fast` chunk compiled cold into an
#      empty compilation cache, whose autotune folder fills, then in a second process with the
#      compiled executables dropped and the autotuning results kept, then a third with XLA's
#      kernel cache of the first kept too (JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES=all, which also
#      compiles LLVM modules in parallel: all three compile that way); packs the results as
#      OUT_DIR/autotune.tar.gz and reports the kernel cache's size (bench/xla_autotune_pack.py)
#   g: `train.py --preset fast` as a user runs it (a fresh compilation cache per process holding
#      only the shipped autotuning results, one process after the other, 200 iterations): as it
#      is (on a GPU both optimisers on one flat vector, AgentConfig.flatten_optimizer's default),
#      per array (--no-flatten-optimizer), and as it is with XLA's code generation on one thread
#      per core (--xla_gpu_force_compilation_parallelism); VARIANTS=pointwise, matmul_all and
#      matmul_all_graph_loops (not among the default three): with --conv-as-matmul pointwise
#      (the GPU default since 2026-12-25, so as_is there) / all (part w), and all with XLA's
#      command buffers extended to while loops and conditionals (with no convolution left, the
#      updates' loop body is all commands; the physics' Cholesky solves, cuSOLVER calls, still
#      keep its loops out); no_matmul: with
#      --conv-as-matmul none, cuDNN's convolutions (the GPU default before 2026-12-25);
#      compile_s and each 100-iteration chunk's wall_s in OUT_DIR/train_<variant>.jsonl (its
#      metrics.jsonl). Each may take ~250 s where no autotuning results are shipped for the card
#      (or for the variant's kernels): give the part one variant per command there.
#      PACK_AUTOTUNE=1 packs each variant's results as OUT_DIR/autotune_<variant>.tar.gz
#      (bench/xla_autotune_pack.py), to ship them. G_LIMIT_S: each process's limit (290 s).
#      RERUN=1: after each, a second process loads that executable from its cache and runs 400
#      iterations (OUT_DIR/train_<variant>_rerun.jsonl; on the fifty-fifth session's H100 the
#      processes that had compiled ran 15-21 ms per iteration slower than those that loaded), and
#      the cache's largest files are listed (OUT_DIR/cache_sizes_<variant>.txt: the executable's
#      size). Each process's host threads' CPU time over 10 s after its first chunk:
#      OUT_DIR/host_threads.jsonl (bench/thread_cpu.py)
#   l: the environment at batch 1 and 4096 with MJX's own solver loops and as it is (on a GPU the
#      solver's loops masked, no control flow: EnvConfig.solver_without_control_flow), then batch 1
#      with XLA's command buffers (CUDA graphs) off, with them extended to while loops and
#      conditionals, and with one solver iteration (a diagnostic of where a launch-bound push
#      spends its time, not a default)
#   r: the protocol's spread for one policy on the card: `checkpoints/best` with its test step (plain
#      SGD 3e-4) and --replays 8 (the scenes as given and 7 jittered copies, all in one batch), as it
#      is and with NetConfig.float32_head on (a copy of the checkpoint whose config.json says so),
#      each in its own process; OUT_DIR/replays_<variant>/ (results.md, results.json, traces).
#      R_LIMIT_S: each process's limit (290 s); R_VARIANTS: which of the two (both). Both share one
#      compilation cache (/tmp/cache-r); PACK_AUTOTUNE=1 packs its autotuning results as
#      OUT_DIR/autotune_r.tar.gz (the evaluation's kernels are not in the shipped archives: a cold
#      4-replay evaluation on a fresh H200 was still autotuning 150 s in, fifty-seventh session)
# Every bench runs under XLA's autotuning level 2, as train.py and evaluate.py do
# (mjxsort.cli.set_gpu_autotune_level; MJXSORT_GPU_AUTOTUNE_LEVEL=4 for XLA's own), but part k's
# variants, which name their level.
set -u
out=${1:?usage: bench/gpu_suite.sh OUT_DIR a|b|c|p|q|t|n|o|w|k|m|l|x|g|r}
part=${2:?usage: bench/gpu_suite.sh OUT_DIR a|b|c|p|q|t|n|o|w|k|m|l|x|g|r}
case "$part" in a|b|c|p|q|t|n|o|w|k|m|l|x|g|r) ;; *) echo "bench/gpu_suite.sh: unknown part '$part' (a|b|c|p|q|t|n|o|w|k|m|l|x|g|r)" >&2; exit 2 ;; esac
mkdir -p "$out"
export PYTHONUNBUFFERED=1
run() {  # run LIMIT_S NAME CMD...: a bench that overruns its limit is stopped, the rest still run
  local limit=$1 name=$2; shift 2
  echo "== $name: $*" >&2
  timeout "$limit" "$@" 2>>"$out/stderr.log" | tee "$out/$name.jsonl"
}
side_by_side() {  # side_by_side BARRIER N NAME XLA_FLAGS train_speed.py-args...: one of N processes that
  # compile with no compilation cache, each with its share of the card (train_speed.py --barrier
  # sets it: JAX takes 75 % by default), and are then timed one at a time; one that fails counts as
  # compiled, so that the others do not wait for it
  local barrier=$1 n=$2 name=$3 xla=$4; shift 4
  (set -o pipefail; run 540 "$name" env -u JAX_COMPILATION_CACHE_DIR XLA_FLAGS="$xla" python3 bench/train_speed.py \
     "$@" --barrier "$barrier:$n" || touch "$barrier/compiled.failed-$name") &
}
heuristic() {
  echo "== heuristic on the protocol" >&2
  timeout 110 python3 evaluate.py --policy heuristic --out /tmp/heuristic-eval --force >>"$out/stderr.log" 2>&1
  cp /tmp/heuristic-eval/results.json "$out/heuristic_results.json" 2>/dev/null
  cp /tmp/heuristic-eval/results.md "$out/heuristic_results.md" 2>/dev/null
}
if [ "$part" = k ]; then
  rm -rf /tmp/compile-barrier; mkdir -p /tmp/compile-barrier
  variants=(as_is pad pad_joint pad_joint_autotune2 as_is_graph_loops)
  common=(--preset fast --n-envs 16 --updates 2 --dtype bfloat16 --chunk 20 --timed-chunks 3)
  for v in "${variants[@]}"; do
    # XLA's own autotuning level (4) but where the variant says 2 (the CLIs' default since the forty-seventh session)
    flags=(); xla=--xla_gpu_autotune_level=4
    case $v in pad) flags=(--pad-acting) ;; pad_joint) flags=(--pad-acting --joint-next-forward) ;;
      pad_joint_autotune2) flags=(--pad-acting --joint-next-forward); xla=--xla_gpu_autotune_level=2 ;;
      as_is_graph_loops) xla="$xla --xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE" ;; esac
    side_by_side /tmp/compile-barrier ${#variants[@]} "train_fast_compile_$v" "$xla" \
      "${common[@]}" "${flags[@]}" --profile-compile "/tmp/compile-profile-$v"
  done
  wait
  exit 0
fi
if [ "$part" = m ]; then
  rm -rf /tmp/level-barrier; mkdir -p /tmp/level-barrier
  levels=(0 1 2 2_no_fusion_autotuner 2_no_triton_gemm)
  for level in "${levels[@]}"; do
    xla=--xla_gpu_autotune_level=${level%%_*}
    # level 2 with convolutions and GEMMs tuned but generic fusions left at XLA's cost model
    [ "$level" = 2_no_fusion_autotuner ] && xla="$xla --xla_gpu_experimental_enable_fusion_autotuner=false"
    # level 2 with every matrix product a cuBLAS call (its few algorithms timed), none a Triton kernel
    [ "$level" = 2_no_triton_gemm ] && xla="$xla --xla_gpu_enable_triton_gemm=false"
    side_by_side /tmp/level-barrier ${#levels[@]} "train_fast_autotune$level" "$xla" \
      --preset fast --n-envs 16 --updates 2 --dtype bfloat16 --chunk 20 --timed-chunks 3
  done
  wait
  exit 0
fi
if [ "$part" = x ]; then
  # JAX's "all": XLA's kernel cache (compiled kernels, one file) besides the autotuning results
  export JAX_COMPILATION_CACHE_DIR=/tmp/autotune-cache JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES=all
  c=$JAX_COMPILATION_CACHE_DIR; rm -rf "$c"; mkdir -p "$c/xla_gpu_per_fusion_autotune_cache_dir"
  fast=(--preset fast --n-envs 16 --updates 2 --dtype bfloat16 --chunk 20 --timed-chunks 2)
  run 330 train_fast_cold python3 bench/train_speed.py "${fast[@]}"
  run 30 autotune_drop_executables python3 bench/xla_autotune_pack.py drop-executables
  mv "$c/xla_gpu_kernel_cache_file" /tmp/kernel-cache-kept 2>/dev/null
  run 200 train_fast_autotune_results python3 bench/train_speed.py "${fast[@]}"
  run 30 autotune_drop_executables_again python3 bench/xla_autotune_pack.py drop-executables
  mv /tmp/kernel-cache-kept "$c/xla_gpu_kernel_cache_file" 2>/dev/null
  run 150 train_fast_autotune_and_kernel_cache python3 bench/train_speed.py "${fast[@]}"
  run 30 autotune_pack python3 bench/xla_autotune_pack.py pack "$out/autotune.tar.gz"
  exit 0
fi
if [ "$part" = g ]; then
  host_threads() {  # host_threads PID METRICS LABEL: the process's host threads' CPU time over 10 s of
    # its second chunk (bench/thread_cpu.py), appended to OUT_DIR/host_threads.jsonl; waits for it
    python3 bench/thread_cpu.py --parent "$1" --after-file "$2" --window 10 --label "$3" >>"$out/host_threads.jsonl" 2>>"$out/stderr.log"
    wait "$1"
  }
  for v in ${VARIANTS:-as_is tree force_parallelism}; do
    flags=(); xla=${XLA_FLAGS:-}
    [ $v = tree ] && flags=(--no-flatten-optimizer)
    [ $v = pointwise ] && flags=(--conv-as-matmul pointwise)
    [ $v = no_matmul ] && flags=(--conv-as-matmul none)
    [ $v = matmul_all ] && flags=(--conv-as-matmul all)
    # and the loops whose bodies are then all commands (the updates') as CUDA graphs too
    [ $v = matmul_all_graph_loops ] && { flags=(--conv-as-matmul all)
      xla="$xla --xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE"; }
    [ $v = force_parallelism ] && xla="$xla --xla_gpu_force_compilation_parallelism=$(nproc)"
    rm -rf "/tmp/cache-$v" "/tmp/run-$v"
    echo "== train_$v" >&2
    env JAX_COMPILATION_CACHE_DIR=/tmp/cache-$v XLA_FLAGS="$xla" timeout "${G_LIMIT_S:-290}" python3 train.py --quiet \
      --preset fast --gamma 0.99 --iterations 200 --out-dir "/tmp/run-$v" "${flags[@]}" 2>>"$out/stderr.log" &
    host_threads $! "/tmp/run-$v/metrics.jsonl" "$v"
    cp "/tmp/run-$v/metrics.jsonl" "$out/train_$v.jsonl" 2>/dev/null
    if [ "${RERUN:-0}" = 1 ]; then  # a new process that loads the executable the first compiled
      rm -rf "/tmp/run2-$v"
      env JAX_COMPILATION_CACHE_DIR=/tmp/cache-$v XLA_FLAGS="$xla" timeout 150 python3 train.py --quiet \
        --preset fast --gamma 0.99 --iterations 400 --out-dir "/tmp/run2-$v" "${flags[@]}" 2>>"$out/stderr.log" &
      host_threads $! "/tmp/run2-$v/metrics.jsonl" "${v}_rerun"
      cp "/tmp/run2-$v/metrics.jsonl" "$out/train_${v}_rerun.jsonl" 2>/dev/null
      find "/tmp/cache-$v" -type f -printf '%s %p\n' 2>/dev/null | sort -n | tail -4 > "$out/cache_sizes_$v.txt"
    fi
    if [ "${PACK_AUTOTUNE:-0}" = 1 ]; then
      rm -f "$out/autotune_$v.tar.gz"
      JAX_COMPILATION_CACHE_DIR=/tmp/cache-$v python3 bench/xla_autotune_pack.py pack "$out/autotune_$v.tar.gz" >>"$out/stderr.log" 2>&1
    fi
  done
  exit 0
fi
if [ "$part" = r ]; then
  rm -rf /tmp/cache-r /tmp/best-float32-head && cp -r checkpoints/best /tmp/best-float32-head
  python3 -c "import json, sys; p = sys.argv[1]; c = json.load(open(p)); c['net']['float32_head'] = True; json.dump(c, open(p, 'w'), indent=1)" \
    /tmp/best-float32-head/config.json
  for v in ${R_VARIANTS:-as_is float32_head}; do
    policy=checkpoints/best; [ $v = float32_head ] && policy=/tmp/best-float32-head
    echo "== replays_$v: evaluate.py --policy $policy --replays 8" >&2
    JAX_COMPILATION_CACHE_DIR=/tmp/cache-r timeout "${R_LIMIT_S:-290}" python3 evaluate.py --policy $policy \
      --adapt-optimizer sgd --adapt-lr 3e-4 --replays 8 --plot-episodes 0 --out "$out/replays_$v" --force >>"$out/stderr.log" 2>&1
    rm -f "$out/replays_$v"/*.png
  done
  if [ "${PACK_AUTOTUNE:-0}" = 1 ]; then  # the shipped results and what the evaluation's kernels added
    rm -f "$out/autotune_r.tar.gz"
    JAX_COMPILATION_CACHE_DIR=/tmp/cache-r python3 bench/xla_autotune_pack.py pack "$out/autotune_r.tar.gz" >>"$out/stderr.log" 2>&1
  fi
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
  # GRAPHS=off: XLA's command buffers (CUDA graphs) off, so that every kernel carries its op name
  # and the profile attributes it to a part (a graph's kernels do not: its time reads as "other")
  name=train_thesis_profile xla=${XLA_FLAGS:-}
  [ "${GRAPHS:-on}" = off ] && name=${name}_graphs_off xla="$xla --xla_gpu_enable_command_buffer="
  run 400 $name env XLA_FLAGS="$xla" python3 bench/train_speed.py --preset thesis --n-envs 1 --updates 1 \
    --dtype float32 --chunk 20 --profile /tmp/profile-train-thesis --profile-iterations 5
  exit 0
fi
if [ "$part" = n ]; then
  fast_update=(--size 64 --dtypes bfloat16 --act "")
  run 200 learner_64_b32 python3 bench/learner_speed.py "${fast_update[@]}" --batches 32
  run 200 learner_64_b128 python3 bench/learner_speed.py "${fast_update[@]}" --batches 128
  exit 0
fi
if [ "$part" = o ]; then
  for v in tree flat; do
    run 270 learner_64_b32_$v python3 bench/learner_speed.py --size 64 --batches 32 --dtypes bfloat16 --act "" \
      --optimizer $v --profile /tmp/profile-learner-64-$v
  done
  exit 0
fi
if [ "$part" = w ]; then
  for v in ${W_VARIANTS:-none pointwise all}; do
    run 270 learner_64_b32_conv_as_matmul_$v python3 bench/learner_speed.py --size 64 --batches 32 --dtypes bfloat16 \
      --act 16 --conv-as-matmul $v --profile /tmp/profile-learner-64-conv-as-matmul-$v
  done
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
