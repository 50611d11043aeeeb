# @package _global_
# The default experiment: the paper's task (its layout, 250-step searches, the tasks of task_count, its
# rewards, a frame-stacked env, double DQN with the target copied every target_update_frames action steps)
# learned by the layout-general planner network (wh_rl.learner.planner, 261 weights) instead of the paper's
# CNN, with the Table 1 recipe's levers that carry over (masked moves, unvisited-first random moves, 3-step
# targets, batch 64, two updates per 40 steps). Scored at the end on the Table 1 protocol (100 blocks of 100
# replications). The paper's own network and recipe: experiment=table1.
defaults:
  - override /model: planner

experiment: planner
env:
  num_envs: 40
  max_steps: 250
collector:
  frames_per_batch: 40
policy:
  mask_obstacles: true
optim:
  lr: 0.001
  lr_end: 0.0001  # decayed over the second half: at 40,000 steps (no decay) 98.11 % within 0 ft, 99.97 % within 5 ft
  lr_decay_from: 0.5
  batch_size: 64
  updates_per_batch: 2
buffer:
  size: 100000
  warmup_frames: 2000
exploration:
  anneal_frames: 20000
  random_moves: unvisited
loss:
  target_update_frames: 2000
  n_steps: 3
  gamma: 0.99
train:
  replications: 80000
  max_frames: 90000  # 7.5 minutes on one thread of the 2-core AMX Xeon host: 100.00 % within 0 ft (README)
eval:
  interval_replications: 500
  blocks: 1
  final_blocks: 100
checkpoint:
  interval_replications: 1000
