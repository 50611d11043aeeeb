# @package _global_
# End to end in well under a minute on a 2-core CPU: the 10x10 layout, 2 tasks, a short budget.
# (Its recipe, lr 1e-3 and 2 updates per 32 frames, is the one the learning test trains longer.)
defaults:
  - override /layout: small

experiment: smoke
task_count: 2
env:
  num_envs: 32
collector:
  frames_per_batch: 32
optim:
  lr: 0.001
  updates_per_batch: 2
buffer:
  size: 20000
  warmup_frames: 500
exploration:
  anneal_frames: 40000
loss:
  target_update_frames: 1600
train:
  replications: 300
eval:
  interval_replications: 300
checkpoint:
  interval_replications: 300
