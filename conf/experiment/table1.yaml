# @package _global_
# Our recipe for the paper's Table 1 (tools/reproduce_table1.py), the default experiment: the paper's
# layout, network, double DQN, rewards, target copy every 10,000 action steps and 250-step limit,
# trained within a 30-minute wall-time budget on a 2-core CPU. Each change from the paper's
# description, why, and the ablation of each lever: docs/recipe.md.
experiment: table1
env:
  num_envs: 40
  max_steps: 250
collector:
  frames_per_batch: 40
model:
  precision: bf16
policy:
  mask_obstacles: true
optim:
  lr: 0.0005
  lr_end: 0.00005  # linear decay over the second half of the budget: steadier argmaxes late, 82.03 -> 83.96% (4 tasks, seed 1)
  lr_decay_from: 0.5
  batch_size: 64
  updates_per_batch: 2
buffer:
  size: 100000
  warmup_frames: 5000
exploration:
  anneal_frames: 100000
  random_moves: unvisited
loss:
  target_update_frames: 10000
  n_steps: 3
  gamma: 0.95  # twice the action gap of 0.99 on paths under 26 cells: the exact-Q* fit needs half the updates
  advantage_learning: 0.9  # widens every action gap tenfold at the fixed point, optimal policy kept: 75 -> 81% (4 tasks)
train:
  replications: 80000
  max_minutes: 30
eval:
  interval_replications: 1000
  blocks: 1
checkpoint:
  interval_replications: 1000
