# @package _global_
# The layout-general selector (docs/results/generalization.md, tools/generalization.py): the planner
# network (wh_rl.learner.planner) trained by the double DQN across 400 generated warehouses of 10-40 cells a
# side (seeds 0-399; docks, aisles 1-3 wide, diagonal cross aisles, blocked cells, internal walls),
# a new map and 1-6 tasks at every reset, padded to a 40x40 frame. The Table 1 recipe's levers that
# carry over (masked moves, unvisited-first random moves, 3-step targets, batch 64, two updates per
# batch); gamma 0.99 so that a move's value still differs from its neighbours' 60 cells from a task.
# The held-out suite (wh_rl.warehouse.suite) uses seeds from 1,000,000 up, which training refuses.
defaults:
  - override /layout: generated
  - override /model: planner

experiment: generalize
task_count: 6
layout:
  generator:
    seed: 0
    count: 400
    height: [10, 40]
    width: [10, 40]
    rack_length: [3, 20]
    aisle_width: [1, 3]
    cross_aisle_width: [1, 3]
    dock_depth: [0, 4]
    diagonal_aisles: [0, 2]
env:
  frame: [40, 40]
  num_envs: 40
  max_steps: 250
  layout_sampling: random
  min_task_count: 1
collector:
  frames_per_batch: 40
policy:
  mask_obstacles: true
exploration:
  anneal_frames: 100000
  random_moves: unvisited
optim:
  lr: 0.001
  batch_size: 64
  updates_per_batch: 2
buffer:
  size: 100000
  warmup_frames: 5000
loss:
  target_update_frames: 4000
  n_steps: 3
  gamma: 0.99
train:
  replications: 1000000
  max_frames: 200000
eval:
  interval_replications: 1000
  blocks: 1
checkpoint:
  interval_replications: 1000
