# @package _global_
# The shipped experiments/models/target1.pt (experiments/models/README.md): target1 (2 particles, random targets,
# exp1's maps, obstacles=pass) trained 4x longer (120,000 episodes, seed 0; experiments/targets.md) and evaluated
# under both decision-time rules it is reported with: the one-step shield (eval.shield: no move that makes an
# undelivered particle collide) and no return to a visited state (eval.avoid_revisits: breaks the greedy straddle
# loop). experiment=target1 itself stays the 30,000-episode recipe without rules, as its seeds were measured.
#   python -m swarm_ppo.train experiment=target1_model seed=0 torch_threads=1        # target1.pt's training config
#   python -m swarm_ppo.evaluate experiment=target1_model eval.checkpoint=experiments/models/target1.pt \
#     eval.num_maps=200 torch_threads=1                                               # its reported row
defaults:
  - target1
  - _self_
experiment_name: target1_model
ppo:
  total_episodes: 120000
eval:
  shield: true
  avoid_revisits: true
