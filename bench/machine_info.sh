# Sourced by the GPU scripts: machine_info FILE writes the card, the date and the jax/flax versions.
machine_info() {
  { nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; date -u +%FT%TZ;
    python3 -c "import jax, flax; print('jax', jax.__version__, 'flax', flax.__version__)"; } > "$1" 2>&1
}
