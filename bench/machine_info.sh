# Sourced by the GPU scripts: machine_info FILE writes the card, the date, the jax/flax versions and
# the host (CPU model, cores, a single-thread probe): machines of one card type compile the same
# program in times up to 1.7x apart (docs/PERFORMANCE.md, fifty-first session), host work.
machine_info() {
  { nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; date -u +%FT%TZ;
    python3 -c "import jax, flax; print('jax', jax.__version__, 'flax', flax.__version__)";
    echo "host: $(lscpu 2>/dev/null | sed -n 's/^Model name: *//p'), $(nproc) cores";
    python3 -c "import time; t = time.perf_counter(); sum(range(20_000_000)); print('host probe: sum(range(2e7)) in %.3f s' % (time.perf_counter() - t))"; } > "$1" 2>&1
}
