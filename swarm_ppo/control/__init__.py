"""Controllers for the env: the baselines, the trained policy as a controller, and the decision-time rules (shield,
revisit guard, stack hand-off)."""
