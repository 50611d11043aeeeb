# python -m wh_rl.train_dispatch [key=value ...]: the learned dispatcher (shift.rule=learned), shift.rule=policy's
# parameters fit by policy search (CMA-ES) on each scenario's training shifts, chosen on validation shifts, then
# a learned value of where each vehicle ends up, kept where it is clearly better on validation (wh_rl.train_dispatch).
# Keys are typed by wh_rl.train_dispatch.TrainDispatchConfig. Each scenario is a line of wh_rl.simulate
# overrides (map, fleet, arrival rate; congestion on): the study's points (docs/results/shift.md: 0.5, 0.85,
# 0.95 and 1.0 times each fleet's capacity), so that every point has its own parameter set.
defaults:
  - wh_rl_train_dispatch_schema
  - _self_

scenarios:
  - shift=paper shift.vehicles=3 shift.arrivals_per_hour=140.5
  - shift=paper shift.vehicles=3 shift.arrivals_per_hour=238.8
  - shift=paper shift.vehicles=3 shift.arrivals_per_hour=266.9
  - shift=paper shift.vehicles=3 shift.arrivals_per_hour=281
  - shift=paper shift.vehicles=10 shift.arrivals_per_hour=256.3
  - shift=paper shift.vehicles=10 shift.arrivals_per_hour=435.8
  - shift=paper shift.vehicles=10 shift.arrivals_per_hour=487
  - shift=paper shift.vehicles=10 shift.arrivals_per_hour=512.7
  - shift=paper shift.vehicles=20 shift.arrivals_per_hour=269.7
  - shift=paper shift.vehicles=20 shift.arrivals_per_hour=458.4
  - shift=paper shift.vehicles=20 shift.arrivals_per_hour=512.4
  - shift=paper shift.vehicles=20 shift.arrivals_per_hour=539.3
  - shift=warehouse shift.vehicles=10 shift.arrivals_per_hour=304.3
  - shift=warehouse shift.vehicles=10 shift.arrivals_per_hour=340.1
  - shift=warehouse shift.vehicles=10 shift.arrivals_per_hour=358
hours: 1.0              # each shift's arrival window (a shift then runs until every task is delivered)
terms: [urgency_weight_s, horizon_s, age_weight, policy.slack_weight_s]  # the policy's parameters searched; its other terms stay off
tardiness_weight: 10.0  # the objective: mean p95 wait + this x mean weighted tardiness (seconds)
trials: 40              # CMA-ES trials a scenario
batch: 8                # trials asked at a time (a generation), run side by side on `jobs` processes
replications: 6         # training streams a trial (seed + 1000; the same for every trial)
validation_replications: 30  # streams scoring the best `top` trials (seed + 2000): the lowest ships
top: 3                  # best trials scored on validation, beside the tuned baselines' weights (the lowest objective
                        # within the baselines' weighted tardiness ships)
across_loads: true      # also score the training-best parameters of the map and fleet's other scenarios (other loads)
baseline_trials: 8      # TPE trials tuning rolling_horizon and hungarian_urgency a scenario, as the study tunes (0: none)
baseline_replications: 5  # training streams a tuning trial
imitation_epochs: 20    # epochs of imitating the training streams' hindsight plans (Fenchel-Young through the assignment; 0: none)
imitation_noise_s: 10.0 # the perturbation of the cost (seconds, Gaussian) that smooths the assignment's argmin
imitation_lr: 0.05      # Adam's step, in units of each weight's searched half-range
hindsight_seconds: 5.0  # the routing solver's time a hindsight plan (as the study's reference)
value_rounds: 2         # rounds of the learned value of each vehicle's post-decision state (0: policy search alone)
value_validation_replications: 10  # validation streams scoring each value round's weights (seed + 2000, the first of them)
value_weights: [0.03, 0.1, 0.3, 1.0, 3.0]  # its weights θ tried on the validation streams (kept only if one is clearly lower: the paired 95 % interval)
gamma_per_s: 0.999      # the value's discount a second between a vehicle's decisions (gamma ** dt)
lmbda: 0.9              # TD(lambda)'s lambda
fit_rounds: 30          # TD(lambda) target refreshes a round
seed: 0
jobs: 1                 # local processes (at most two on this project's 2-core machines)
sweep: runs/train_dispatch   # every shift run, kept: a rerun goes on where it stopped
storage: null           # the CMA-ES studies (null: a journal file in `sweep`; an RDB URL to share them)
out: models/dispatch.pt
merge: false            # true: keep the scenarios `out` holds for other maps, fleets or rates (false: only these)

hydra:
  run:
    dir: outputs/train_dispatch/${now:%Y-%m-%d}/${now:%H-%M-%S}
