# @package _global_
# Experiment 4, computational efficiency (paper §4.4, Table 1), 10^3 column: the 10-particle model of
# exp3 delivering 2, 3, 5, 10 and 20 particles on the same 100 maps of exp1's setting, timed one map
# at a time (the paper's protocol) and batched, beside our A*/Dijkstra and scipy's Dijkstra.
#   python -m swarm_ppo.evaluate experiment=exp4_10 eval.checkpoint=outputs/exp3_p10_10/seed0/<run>
defaults:
  - override /data: room10
  - override /model: doubled
experiment_name: exp4_10
env:
  num_particles: 10
  start_box: 3
  max_steps: 50
eval:
  controller: checkpoint
  particles: [2, 3, 5, 10, 20]
  num_maps: 100
  timing: true
  report: experiments/exp4_10.md
