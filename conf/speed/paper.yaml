# @package _global_
# The paper's computation: fp32, whole minibatches, rendered rollout storage (the dataclass defaults).
