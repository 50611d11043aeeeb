experiment: table1
task_count: 3
seed: 0
device: auto
resume: null
layout:
  name: paper
  cell_ft: 5.0
  map: '##########################

    #........................#

    #........................#

    #........................#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #.SS..SS..SS..SS..SS..SS.#

    #........................#

    #........................#

    #........................#

    ##########################

    '
  path: null
  generator: null
env:
  num_envs: 40
  max_steps: 250
  frame_stack: 4
  layout_sampling: fixed
  frame: null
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
  name: paper_cnn
  channels:
  - 32
  - 64
  - 64
  kernels:
  - 7
  - 4
  - 3
  strides:
  - 1
  - 2
  - 1
  dilations:
  - 1
  - 1
  - 1
  hidden: 512
  obs_scale: 0.1
  precision: bf16
exploration:
  eps_start: 1.0
  eps_end: 0.05
  anneal_frames: 100000
  random_moves: unvisited
policy:
  mask_obstacles: true
loss:
  gamma: 0.95
  loss_function: l2
  double_dqn: true
  target_update_frames: 10000
  n_steps: 3
  advantage_learning: 0.9
optim:
  lr: 0.0005
  lr_end: 5.0e-05
  lr_decay_from: 0.5
  batch_size: 64
  updates_per_batch: 2
  max_grad_norm: 10.0
  fused: true
buffer:
  size: 100000
  warmup_frames: 5000
  hindsight_goals: 0
collector:
  frames_per_batch: 40
  num_collectors: 0
train:
  replications: 80000
  max_frames: 1300000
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
