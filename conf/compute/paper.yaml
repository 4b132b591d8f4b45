# The paper's computation: fp32, whole minibatches, rendered rollout storage (ComputeConfig defaults).
