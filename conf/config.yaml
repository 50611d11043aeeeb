# wh_rl: one run. Groups: layout (the map), model (the Q-network), experiment (presets).
defaults:
  - wh_rl_schema
  - layout: paper
  - _self_

task_count: 4
seed: 0
device: auto
