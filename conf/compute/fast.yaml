# The levers that paid on a 2-core AVX-512/AMX CPU (docs/performance.md): bf16 autocast, 256-sample
# microbatches and inference pieces, state rollout storage. The same algorithm; float rounding differs.
# Tuned for 20^3 maps: on 10^3, bf16 without microbatches is faster (add compute.microbatch_size=0).
precision: bf16
inference_chunk: 256
microbatch_size: 256
rollout_storage: state
