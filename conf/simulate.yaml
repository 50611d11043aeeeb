# python -m wh_rl.simulate [layout=paper] [shift=paper] [shift.rule=nearest] [shift.vehicles=10] ...
# A fleet of vehicles over a warehouse shift (wh_rl.fleet.shift). Keys are typed by
# wh_rl.config.fleet.SimulateConfig; `layout` is the group of training and evaluation,
# `shift` the shift's own (conf/shift/). A -m sweep also writes <sweep dir>/shift.md, the
# jobs side by side (wh_rl.fleet.report.SideBySide).
defaults:
  - wh_rl_simulate_schema
  - layout: paper
  - shift: paper
  - _self_
  - override hydra/callbacks: sweep_failures

hydra:
  run:
    dir: outputs/simulate/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/simulate/${now:%Y-%m-%d}/${now:%H-%M-%S}
  callbacks:
    side_by_side:
      _target_: wh_rl.fleet.report.SideBySide
