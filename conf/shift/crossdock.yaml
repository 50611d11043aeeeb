# @package _global_
# A shift on the crossdock map (this option picks layout=crossdock): tasks at its marked dock
# positions ('T'), drop-off at two stations in its right-hand dock area. Global package, so
# that the option can choose the layout; every shift key is typed by wh_rl.config.fleet.ShiftConfig.
defaults:
  - override /layout: crossdock

shift:
  stations: [[10, 28], [18, 28]]
  start_cells: null       # null: vehicle i starts at station i mod len(stations)
  vehicles: 6
  hours: 8
  arrivals_per_hour: 100
  cell_seconds: 1.0
  pickup_seconds: 10
  dropoff_seconds: 10
  priority_shares: [0.7, 0.2, 0.1]
  due_after_s: [1800, 900, 300]
