# The levers that paid on a 2-core AVX-512/AMX CPU (docs/performance.md): bf16 autocast, the conv stack once per
# map and in windows around the particles (20^3 maps; 10^3 maps run densely), whole minibatches, 256-sample
# inference pieces, state rollout storage. The same algorithm; float rounding differs.
precision: bf16
inference_chunk: 256
microbatch_size: 0
rollout_storage: state
particle_windows: true
