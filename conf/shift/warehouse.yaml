# @package _global_
# A shift on the 63x161 warehouse (this option picks layout=warehouse): three drop-off stations on
# the top dock's first row, the vehicles parked along the dock's wall (congestion on: homes near the
# stations). Global package, so that the option can choose the layout; every shift key is typed by
# wh_rl.config.fleet.ShiftConfig.
defaults:
  - override /layout: warehouse

shift:
  stations: [[1, 40], [1, 80], [1, 120]]
  start_cells: null
  vehicles: 10
  hours: 8
  arrivals_per_hour: 150
  cell_seconds: 1.0
  pickup_seconds: 10
  dropoff_seconds: 10
  priority_shares: [0.7, 0.2, 0.1]
  due_after_s: [1800, 900, 300]
