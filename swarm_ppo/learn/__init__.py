"""Learning: the network, PPO, the trainer, imitation of the oracle, checkpoints and how the network computes
(precision, particle windows)."""
