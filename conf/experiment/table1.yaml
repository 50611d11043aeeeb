# @package _global_
# Our recipe for the paper's Table 1 (tools/reproduce_table1.py), the default experiment: the paper's
# layout, network, double DQN, rewards, target copy every 10,000 action steps and 250-step limit,
# trained for 1.3 million action steps (65,000 updates: about 42 minutes in bf16 on a 2-core AMX CPU,
# about 98 in fp32 on a 2-core AVX2 one; README).
# The budget is counted in action steps, not minutes, so that a run's figures do not depend on the
# host's pace; the time to the paper's figure is measured in minutes beside it. Each change from the
# paper's description, why, and the ablation of each lever: docs/recipe.md.
experiment: table1
env:
  num_envs: 40
  max_steps: 250
collector:
  frames_per_batch: 40
model:
  precision: auto  # bf16 where the CPU (AMX-BF16, AVX512-BF16) or GPU computes it natively: twice the updates; fp32 elsewhere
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
  max_frames: 1300000  # a wall-time budget gave the same seed 41,518 to 65,322 updates on this shared host
eval:
  interval_replications: 1000
  blocks: 1
checkpoint:
  interval_replications: 1000
