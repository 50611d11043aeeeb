# @package _global_
# Training across generated warehouses (docs/results/generalization.md, tools/generalization.py):
# a new map at every reset, drawn from 200 small generated maps (seeds 0-199, 10-16 cells a side, where
# a random walk still finds tasks), padded to a 34x34 frame so that the paper's CNN takes the held-out
# maps (16-32 a side, crossdock 20x34) and the paper layout (26x26); the Table 1 recipe's lr, batch,
# n-step, replay and epsilon schedule with a shorter target period for a short CPU budget, without table1's later levers
# (masked moves, unvisited-first random moves, gamma 0.95, advantage learning, lr decay, precision auto: docs/recipe.md).
# model=fcn needs no frame: env.frame=null is only faster.
# The held-out suite (wh_rl.suite) uses seeds from 1,000,000 up, which training refuses.
defaults:
  - override /layout: generated

experiment: generalize
layout:
  generator:
    seed: 0
    count: 200
    height: [10, 16]
    width: [10, 16]
env:
  frame: [34, 34]
  num_envs: 40
  max_steps: 250
  layout_sampling: random
collector:
  frames_per_batch: 40
optim:
  lr: 0.0005
  batch_size: 64
  updates_per_batch: 2
buffer:
  size: 100000
  warmup_frames: 5000
exploration:
  anneal_frames: 100000
loss:
  target_update_frames: 4000
  n_steps: 3
train:
  replications: 80000
  max_minutes: 20
eval:
  interval_replications: 1000
  blocks: 1
checkpoint:
  interval_replications: 1000
