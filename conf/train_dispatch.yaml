# python -m wh_rl.train_dispatch [key=value ...]: the learned dispatcher (shift.rule=learned), trained by a
# double DQN in the SimPy shift (wh_rl.fleet.dispatch_env). Keys are typed by wh_rl.train_dispatch.TrainDispatchConfig.
# Each scenario is a line of wh_rl.simulate overrides; the arrival rates are 0.7, 0.85 and 1.0 times each fleet's
# capacity as tools/compare_dispatch.py measured it (docs/results/shift.md, "Capacity"), congestion on.
defaults:
  - wh_rl_train_dispatch_schema
  - _self_

scenarios:
  - shift=paper shift.vehicles=3 shift.arrivals_per_hour=197
  - shift=paper shift.vehicles=3 shift.arrivals_per_hour=239
  - shift=paper shift.vehicles=3 shift.arrivals_per_hour=281
  - shift=paper shift.vehicles=10 shift.arrivals_per_hour=359
  - shift=paper shift.vehicles=10 shift.arrivals_per_hour=436
  - shift=paper shift.vehicles=10 shift.arrivals_per_hour=513
  - shift=paper shift.vehicles=20 shift.arrivals_per_hour=377
  - shift=paper shift.vehicles=20 shift.arrivals_per_hour=458
  - shift=paper shift.vehicles=20 shift.arrivals_per_hour=539
hours: 1.0              # each training shift's arrival window (the shift then runs until every task is delivered)
steps: 40000            # agent decisions (choices among two or more open tasks)
frames_per_batch: 64
updates_per_batch: 8
batch_size: 128
buffer_size: 100000
learning_starts: 1000
lr: 0.0005
gamma: 0.98             # per decision
tau: 0.005              # SoftUpdate of the target network
eps_start: 0.3
eps_end: 0.02
eps_steps: 20000
hidden: 64
prior_weight_s: 1000.0  # the prior's urgency weight (hungarian_urgency's cost, before training)
max_tasks: 8            # tasks offered a step: half the nearest, half the most urgent
cost_scale_s: 1000.0    # reward = -(wait^2 / wait_scale_s + lateness_weight x class weight x lateness) / this,
wait_scale_s: 300.0     #   per delivered task (wh_rl.fleet.dispatch_env)
lateness_weight: 10.0
seed: 0
save_every_steps: 5000
out: models/dispatch.pt
progress: true

hydra:
  run:
    dir: outputs/train_dispatch/${now:%Y-%m-%d}/${now:%H-%M-%S}
