experiment: generalize
task_count: 6
seed: 0
device: auto
resume: null
layout:
  name: generated
  cell_ft: 5.0
  map: null
  path: null
  generator:
    seed: 0
    height:
    - 10
    - 40
    width:
    - 10
    - 40
    orientation: random
    rack_depth:
    - 1
    - 2
    rack_length:
    - 3
    - 20
    aisle_width:
    - 1
    - 3
    cross_aisle_width:
    - 1
    - 3
    blocked_fraction: 0.03
    internal_walls:
    - 0
    - 1
    dock_depth:
    - 0
    - 4
    diagonal_aisles:
    - 0
    - 2
    count: 400
env:
  num_envs: 40
  max_steps: 250
  frame_stack: 4
  layout_sampling: random
  min_task_count: 1
  frame:
  - 40
  - 40
  rewards:
    task: 1.0
    obstacle: -1.0
    revisit: -0.05
    step: -0.01
  codes:
    free: 0
    obstacle: -1
    visited: -5
    task: 100
    vehicle: 33
model:
  name: planner
  channels: []
  kernels: []
  strides: []
  dilations: []
  hidden: 32
  obs_scale: 1.0
  precision: fp32
  iterations: null
exploration:
  eps_start: 1.0
  eps_end: 0.05
  anneal_frames: 100000
  random_moves: unvisited
policy:
  mask_obstacles: true
loss:
  gamma: 0.99
  loss_function: l2
  double_dqn: true
  target_update_frames: 4000
  n_steps: 3
  advantage_learning: 0.0
optim:
  lr: 0.001
  lr_end: null
  lr_decay_from: 0.0
  batch_size: 64
  updates_per_batch: 2
  max_grad_norm: 10.0
  fused: true
  ema_decay: 0.0
buffer:
  size: 100000
  warmup_frames: 5000
  hindsight_goals: 0
collector:
  frames_per_batch: 40
  num_collectors: 0
train:
  replications: 1000000
  max_frames: 600000
  max_minutes: null
  progress: false
  flush_denormal: true
eval:
  interval_replications: 1000
  blocks: 1
  block_size: 100
  at_end: true
trace:
  every: 0
logger:
  backend: csv
  project: wh_rl
checkpoint:
  interval_replications: 1000
