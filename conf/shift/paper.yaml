# A shift on the paper's warehouse (layout=paper). The paper's map has no stations, so this
# option places two drop-off stations on its bottom aisle, row 24 (rows and columns count
# from 0 at the map's top left), under the third and the fourth rack columns' gaps.
# Every key is typed by wh_rl.config.fleet.ShiftConfig.
stations: [[24, 7], [24, 18]]
start_cells: null       # null: vehicle i starts at station i mod len(stations)
vehicles: 10
hours: 8
arrivals_per_hour: 125  # about 1,000 tasks in an 8-hour shift
cell_seconds: 1.0       # one 5 ft cell a second (1.5 m/s)
pickup_seconds: 10
dropoff_seconds: 10
priority_shares: [0.7, 0.2, 0.1]  # priority classes 0, 1, 2 (2 is the most urgent)
due_after_s: [1800, 900, 300]     # due this long after arrival, by class
