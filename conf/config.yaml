# wh_rl: one run. Groups: layout (the map), model (the Q-network), experiment (presets that
# override the defaults below). Every key is typed by the schema wh_rl.config.Config.
# The default experiment, planner, learns the paper's task with the planner network in minutes;
# experiment=table1 is the paper's CNN with our Table 1 recipe, experiment=paper the literal reading.
defaults:
  - wh_rl_schema
  - layout: paper
  - model: paper_cnn
  - _self_
  - experiment: planner
  - override hydra/callbacks: sweep_failures

task_count: 4
seed: 0
device: auto
