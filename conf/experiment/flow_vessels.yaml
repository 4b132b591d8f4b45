# @package _global_
# Delivery against the flow (issue 44, experiments/flow.md): 20^3 vessel networks (data.generator=tunnels), 10
# particles from {0..3}^3, a random interior target per episode (the dose case: no corner clamps a particle in),
# obstacles=pass, 200 steps. nav_scale's recipe (ego views of the free-path field, the one-step shield and the
# stack hand-off in training) trained under drift with the intensities drawn per episode (env.drift_randomise:
# flow up to 1, Brownian up to 0.2, actuation error up to 0.1), the views showing the flow (env.ego_flow).
# 20,000 episodes: most run the 200 steps, so this is about the env steps of nav_scale's 60,000 shorter ones.
# Controllers are compared at fixed intensities: env.drift_randomise=false env.flow_strength=... (flow_grid.sh).
#   python -m swarm_ppo.train experiment=flow_vessels seed=0 torch_threads=1
defaults:
  - nav_scale
  - _self_
experiment_name: flow_vessels
data:
  generator: tunnels
env:
  target: random
  max_steps: 200
  flow_strength: 1.0
  brownian: 0.2
  actuation_error: 0.1
  drift_randomise: true
  ego_flow: true
ppo:
  total_episodes: 20000
eval:
  particles: [10]
  record_dose: true  # also at the grid's zero level, where nothing drifts
