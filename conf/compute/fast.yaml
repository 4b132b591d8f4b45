# The levers that paid on a 2-core AVX-512/AMX CPU (docs/performance.md): bf16 autocast where the hardware has it,
# the conv stack once per map and in windows around the particles (20^3 maps; 10^3 maps run densely), whole
# minibatches, 256-sample inference pieces, state rollout storage. The same algorithm; float rounding differs.
precision: auto  # bf16 only where the CPU or GPU has bf16 instructions (swarm_ppo/precision.py)
inference_chunk: 256
microbatch_size: 0
rollout_storage: state
particle_windows: true
