"""The learned dispatcher (wh_rl.fleet.learned, wh_rl.train_dispatch): it decides exactly as shift.rule=policy with
the parameters its model holds for the site and fleet (the scenario nearest the shift's rate), training by
policy search writes a model it loads and a rerun goes on from the kept shifts, and bad models and bad keys are
one line."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from wh_rl.fleet.learned import learned_shift, load_model, save_model, site_key
from wh_rl.fleet.simulation import compose, prepare, run
from wh_rl.simulate import main as simulate_main
from wh_rl.train_dispatch import TrainDispatchConfig, check_scenarios, train
from wh_rl.train_dispatch import main as train_main

pytest.importorskip("cmaes", reason="the study extra (pip install -e .[study]) is not installed")

ROOT = Path(__file__).resolve().parents[2]
BUSY = ["shift=paper", "shift.vehicles=6", "shift.arrivals_per_hour=330", "shift.hours=0.3", "shift.replications=1"]
SLOW = {"urgency_weight_s": 300.0, "horizon_s": 20.0, "age_weight": 0.0, "policy.next_weight": 0.0}
FAST = {"urgency_weight_s": 1500.0, "horizon_s": 90.0, "age_weight": 2.0, "policy.next_weight": 0.5}


def model_file(path: Path, site: str, vehicles: int = 6) -> Path:
    """A model with two scenarios of the paper map's fleet of ``vehicles``: 200/h (SLOW) and 330/h (FAST)."""
    save_model(path, [{"site": site, "map": "paper", "vehicles": vehicles, "rate": 200.0, "params": SLOW},
                      {"site": site, "map": "paper", "vehicles": vehicles, "rate": 330.0, "params": FAST}], {})
    return path


def test_learned_decides_exactly_as_policy_with_the_models_parameters(tmp_path):
    plan = prepare(compose(BUSY))
    path = model_file(tmp_path / "d.pt", site_key(plan.site.layout))
    learned = prepare(compose([*BUSY, "shift.rule=learned", f"shift.model={path}"]))
    policy = prepare(compose([*BUSY, "shift.rule=policy", *(f"shift.{k}={v}" for k, v in FAST.items())]))
    (got,), _ = run(learned)
    (expected,), _ = run(policy)
    assert [(d.vehicle, d.assigned_s, d.done_s) for d in got.deliveries] == \
        [(d.vehicle, d.assigned_s, d.done_s) for d in expected.deliveries]
    assert len(expected.deliveries) > 80 and max(d.open_tasks for d in expected.decisions) >= 4


def test_a_shift_takes_its_fleets_scenario_nearest_its_rate(tmp_path):
    plan = prepare(compose(BUSY))
    model = load_model(replace(plan.cfg.shift, rule="learned",
                               model=str(model_file(tmp_path / "d.pt", site_key(plan.site.layout)))))
    near_slow = learned_shift(replace(plan.cfg.shift, arrivals_per_hour=260.0), plan.site, model)
    assert (near_slow.rule, near_slow.urgency_weight_s, near_slow.horizon_s, near_slow.policy.next_weight) == \
        ("policy", 300.0, 20.0, 0.0)
    near_fast = learned_shift(replace(plan.cfg.shift, arrivals_per_hour=270.0), plan.site, model)
    assert (near_fast.urgency_weight_s, near_fast.horizon_s, near_fast.age_weight, near_fast.policy.next_weight) == \
        (1500.0, 90.0, 2.0, 0.5)
    with pytest.raises(Exception, match=r"no dispatcher trained for map 'paper' with 7 vehicles \(it holds paper with "
                                        r"6 vehicles\); train one: python -m wh_rl.train_dispatch"):
        learned_shift(replace(plan.cfg.shift, vehicles=7), plan.site, model)


TOY = TrainDispatchConfig(scenarios=["shift=paper shift.vehicles=2 shift.arrivals_per_hour=150"], hours=0.1, trials=4,
                          batch=2, replications=2, validation_replications=2, top=2, value_rounds=0,
                          value_validation_replications=2, baseline_trials=2, baseline_replications=1, imitation_epochs=0)


def test_training_writes_a_model_the_rule_loads_and_a_rerun_runs_nothing_again(tmp_path, capsys):
    cfg = replace(TOY, sweep=str(tmp_path / "sweep"), out=str(tmp_path / "d.pt"))
    plans = check_scenarios(cfg)
    storage = f"sqlite:///{tmp_path / 'studies.db'}"
    (entry,) = train(cfg, plans, storage)
    saved = torch.load(tmp_path / "d.pt", weights_only=False)
    assert saved["kind"] == "wh_rl.dispatch_policy" and saved["scenarios"] == [entry]
    assert (entry["map"], entry["vehicles"], entry["rate"], entry["site"]) == \
        ("paper", 2, 150.0, site_key(plans[0].site.layout))
    assert set(entry["params"]) == {"urgency_weight_s", "horizon_s", "age_weight", "policy.loaded_weight",
                                    "policy.slack_weight_s", "policy.slack_scale_s", "policy.next_weight",
                                    "policy.traffic_weight_s"}  # the searched four, and the others off
    assert entry["params"]["policy.next_weight"] == 0.0 and entry["params"]["policy.slack_scale_s"] == 300.0
    assert entry["params"]["age_weight"] >= 0.0 and entry["params"]["policy.slack_weight_s"] >= 0.0
    assert entry["value"] is None and entry["value_rounds"] == []  # value_rounds=0: policy search alone
    assert all(float(f"{v:.6g}") == v for v in entry["params"].values())  # as its validation jobs ran them
    assert "scenario 1/1 (shift=paper shift.vehicles=2 shift.arrivals_per_hour=150)" in capsys.readouterr().err
    shift = prepare(compose(["shift=paper", "shift.vehicles=2", "shift.arrivals_per_hour=150", "shift.hours=0.1",
                             "shift.replications=1", "shift.rule=learned", f"shift.model={tmp_path / 'd.pt'}"]))
    assert learned_shift(shift.cfg.shift, shift.site, shift.model).urgency_weight_s == entry["params"]["urgency_weight_s"]
    jobs = sorted((tmp_path / "sweep" / "jobs").iterdir())
    stamps = [p.stat().st_mtime_ns for p in jobs]
    assert train(cfg, plans, storage) == [entry]  # the same studies and shifts: nothing runs again
    assert [p.stat().st_mtime_ns for p in sorted((tmp_path / "sweep" / "jobs").iterdir())] == stamps


def test_what_ships_validates_at_least_as_well_as_the_search_and_every_tuned_baseline(tmp_path):
    from types import SimpleNamespace

    from wh_rl.study.dispatch import tune_shifts
    from wh_rl.train_dispatch import streams

    cfg = replace(TOY, sweep=str(tmp_path / "sweep"), out=str(tmp_path / "d.pt"), terms=["age_weight"])
    storage = f"sqlite:///{tmp_path / 'studies.db'}"
    (entry,) = train(cfg, check_scenarios(cfg), storage)
    engine = SimpleNamespace(tool="t", sweep=tmp_path / "sweep", jobs=1, cluster=None, storage=storage, seed=0,
                             tune_trials=2)  # the study's tuner on the same streams: the same studies
    (line,) = cfg.scenarios
    tuned = tune_shifts(engine, {line: streams(cfg, line, 1000, 1)})[line]
    assert entry["baselines"] == tuned and set(tuned) == {"rolling_horizon", "hungarian_urgency"}
    sources = [v["source"] for v in entry["validated"]]
    assert sources == ["search", "search", "start", "hungarian_urgency", "rolling_horizon"]  # top 2, then the rest
    by_source = {v["source"]: v for v in entry["validated"]}
    off = {"age_weight": 0.0, "policy.loaded_weight": 0.0, "policy.slack_weight_s": 0.0, "policy.next_weight": 0.0,
           "policy.traffic_weight_s": 0.0, "policy.slack_scale_s": 300.0}
    assert by_source["rolling_horizon"]["params"] == {**off, **tuned["rolling_horizon"]}  # not the fixed λ and horizon
    assert by_source["hungarian_urgency"]["params"] == {**off, "horizon_s": 0.0, **tuned["hungarian_urgency"]}
    assert by_source["start"]["params"] == {**off, "urgency_weight_s": 1000.0, "horizon_s": 80.0}
    bound = max(1.0, min(v["validation_tardiness_s"] for v in entry["validated"][3:]))  # the baselines' or the floor
    assert entry["tardiness_bound_s"] == bound
    best = min((v for v in entry["validated"] if v["validation_tardiness_s"] <= bound),
               key=lambda v: v["validation_objective"])
    assert (entry["source"], entry["params"], entry["policy_validation_objective"]) == \
        (best["source"], best["params"], best["validation_objective"])
    assert train(replace(cfg, baseline_trials=0), check_scenarios(cfg), storage)[0]["validated"] == \
        entry["validated"][:3]  # without tuned baselines: the search's own and its start


def test_each_load_validates_the_searched_parameters_of_its_fleets_other_loads(tmp_path, capsys):
    cfg = replace(TOY, sweep=str(tmp_path / "sweep"), out=str(tmp_path / "d.pt"), baseline_trials=0,
                  scenarios=[*TOY.scenarios, "shift=paper shift.vehicles=2 shift.arrivals_per_hour=120",
                             "shift=paper shift.vehicles=3 shift.arrivals_per_hour=150"])
    storage = f"sqlite:///{tmp_path / 'studies.db'}"
    at_150, at_120, three = train(cfg, check_scenarios(cfg), storage)
    assert [v["source"] for v in at_150["validated"]] == ["search", "search", "start", "search at 120/h"]
    assert [v["source"] for v in at_120["validated"]] == ["search", "search", "start", "search at 150/h"]
    assert [v["source"] for v in three["validated"]] == ["search", "search", "start"]  # another fleet: none
    assert at_150["validated"][3]["params"] == at_120["validated"][0]["params"]  # the other's training best
    assert at_120["validated"][3]["params"] == at_150["validated"][0]["params"]
    err = capsys.readouterr().err
    assert err.index("search 3/3 (shift=paper shift.vehicles=3") < err.index("scenario 1/3 (")  # every search first
    alone = train(replace(cfg, across_loads=False), check_scenarios(cfg), storage)
    assert [e["validated"] for e in alone] == [at_150["validated"][:3], at_120["validated"][:3], three["validated"]]


def test_imitation_refits_the_searched_policy_and_ships_only_where_it_validates_lower(tmp_path, capsys):
    cfg = replace(TOY, sweep=str(tmp_path / "sweep"), out=str(tmp_path / "d.pt"), imitation_epochs=2,
                  hindsight_seconds=0.2)
    storage = f"sqlite:///{tmp_path / 'studies.db'}"
    (entry,) = train(cfg, check_scenarios(cfg), storage)
    imitation = entry["imitation"]
    searched = next(v for v in entry["validated"] if v["params"] == entry["search_params"])
    assert imitation["decisions"] > 0
    assert [h["epoch"] for h in imitation["history"]] == [0, 1, 2]
    assert set(imitation["params"]) == set(searched["params"])
    assert {k for k in imitation["params"] if imitation["params"][k] != searched["params"][k]} <= \
        {"urgency_weight_s", "age_weight", "policy.slack_weight_s"}  # the searched linear terms only
    if imitation["kept"]:  # kept only where it validates lower (clearly: policy_search.clearly_lower) and in time
        assert imitation["validation_objective"] < searched["validation_objective"]
        assert imitation["validation_tardiness_s"] <= entry["tardiness_bound_s"]
    assert "validation_figures" not in imitation  # the per-replication figures are not kept in the model
    assert (entry["params"], entry["source"]) == ((imitation["params"], "imitation") if imitation["kept"] else
                                                  (searched["params"], searched["source"]))
    assert "imitation of " in capsys.readouterr().err
    (plans,) = (tmp_path / "sweep").glob("imitation_*.pt")
    stamp = plans.stat().st_mtime_ns
    (again,) = train(cfg, check_scenarios(cfg), storage)  # the expert's decisions read back: no plan made again
    assert again["imitation"]["params"] == imitation["params"] and plans.stat().st_mtime_ns == stamp
    assert "hindsight plan " not in capsys.readouterr().err


def test_merge_keeps_the_other_scenarios_of_the_model_and_replaces_the_trained_one(tmp_path):
    from wh_rl.train_dispatch import kept_scenarios

    cfg = replace(TOY, sweep=str(tmp_path / "sweep"), out=str(tmp_path / "d.pt"), merge=True, value_rounds=1,
                  value_weights=[10.0], fit_rounds=2)
    plans = check_scenarios(cfg)
    site = site_key(plans[0].site.layout)
    other = {"site": site, "map": "paper", "vehicles": 6, "rate": 200.0, "params": SLOW}
    stale = {"site": site, "map": "paper", "vehicles": 2, "rate": 150.0, "params": FAST}
    save_model(tmp_path / "d.pt", [other, stale], {})
    kept = kept_scenarios(cfg, plans)
    assert kept == [other]  # the scenario trained again is replaced
    (entry,) = train(cfg, plans, f"sqlite:///{tmp_path / 'studies.db'}", kept)
    assert [s["params"] for s in torch.load(tmp_path / "d.pt", weights_only=False)["scenarios"]] == \
        [SLOW, entry["params"]]
    assert kept_scenarios(replace(cfg, merge=False), plans) == []  # without merge: only what is trained
    assert kept_scenarios(replace(cfg, out=str(tmp_path / "new.pt")), plans) == []  # no file yet: a new model


def test_value_rounds_are_kept_only_where_they_beat_the_policy_and_a_rerun_fits_nothing_again(tmp_path, capsys):
    cfg = replace(TOY, sweep=str(tmp_path / "sweep"), out=str(tmp_path / "d.pt"), value_rounds=2,
                  value_weights=[10.0, 100.0], fit_rounds=3)
    plans = check_scenarios(cfg)
    storage = f"sqlite:///{tmp_path / 'studies.db'}"
    (entry,) = train(cfg, plans, storage)
    rounds = entry["value_rounds"]
    assert [sorted(r["validation_objective_by_weight"]) for r in rounds] == [["10", "100"]] * 2
    best = entry["policy_validation_objective"]  # a round is kept only if its best weight within the tardiness
    bound = entry["tardiness_bound_s"]  # bound beats the best so far
    assert bound >= 1.0
    for r in rounds:
        within = {w: o for w, o in r["validation_objective_by_weight"].items()
                  if r["validation_tardiness_by_weight"][w] <= bound}
        assert r["states"] > 0 and len(r["td_loss"]) == 3
        if r["kept"]:  # its best weight within the bound lower than the best so far (clearly: clearly_lower)
            assert within and min(within.values()) < best
            best = min(within.values())
    assert entry["validation_objective"] == best
    kept = [k for k, r in enumerate(rounds) if r["kept"]]
    assert (entry["value"] is None) == (not kept)
    if kept:
        assert entry["value"]["round"] == kept[-1] and entry["value"]["weight_s"] in (10.0, 100.0)
    assert capsys.readouterr().err.count("wh_rl.train_dispatch: value round ") == 2
    fits = sorted((tmp_path / "sweep").glob("value_*.pt"))
    stamps = [p.stat().st_mtime_ns for p in [*fits, *sorted((tmp_path / "sweep" / "jobs").iterdir())]]
    (again,) = train(cfg, plans, storage)  # every fit and shift read back
    assert again["value_rounds"] == rounds and again["validation_objective"] == entry["validation_objective"]
    assert [p.stat().st_mtime_ns for p in [*fits, *sorted((tmp_path / "sweep" / "jobs").iterdir())]] == stamps


def test_learned_weighs_its_scenarios_value_exactly_as_policy_with_that_value_file(tmp_path):
    from wh_rl.fleet import value

    plan = prepare(compose(BUSY))
    names = value.feature_names(len(plan.cfg.shift.priority_shares))
    torch.manual_seed(3)
    net = value.value_network(len(names))
    value.save_value(tmp_path / "v.pt", net, names, 0.999, {})
    entry = {"site": site_key(plan.site.layout), "map": "paper", "vehicles": 6, "rate": 330.0, "params": FAST,
             "value": {"weight_s": 40.0, "round": 0, "model": value.value_payload(net, names, 0.999, {})}}
    save_model(tmp_path / "d.pt", [entry], {})
    learned = prepare(compose([*BUSY, "shift.rule=learned", f"shift.model={tmp_path / 'd.pt'}"]))
    policy = prepare(compose([*BUSY, "shift.rule=policy", *(f"shift.{k}={v}" for k, v in FAST.items()),
                              f"shift.policy.value_model={tmp_path / 'v.pt'}", "shift.policy.value_weight_s=40"]))
    alone = prepare(compose([*BUSY, "shift.rule=policy", *(f"shift.{k}={v}" for k, v in FAST.items())]))
    (got,), _ = run(learned)
    (expected,), _ = run(policy)
    (without,), _ = run(alone)
    decided = [(d.vehicle, d.assigned_s, d.done_s) for d in got.deliveries]
    assert decided == [(d.vehicle, d.assigned_s, d.done_s) for d in expected.deliveries]
    assert decided != [(d.vehicle, d.assigned_s, d.done_s) for d in without.deliveries]  # the value decides


BAD_MODELS = {
    "missing": (lambda d: str(d / "none.pt"), "{d}/none.pt: model not found (train one: python -m wh_rl.train_dispatch)"),
    "a task selector": (lambda d: str(ROOT / "models" / "paper-2tasks.pt"), "is not a dispatcher model"),
    "empty": (lambda d: str(d / "empty.pt"), "holds no trained scenario; train it: python -m wh_rl.train_dispatch"),
    "another fleet": (lambda d: str(d / "other.pt"), "no dispatcher trained for map 'paper' with 10 vehicles"),
    "a value of other features": (lambda d: str(d / "features.pt"), "reads the features ['row', 'col', 'next_leg', "
                                  "'free_in', 'open_class0', 'open_class1', 'shift_time'], this shift's are"),
}


def foreign_value_model(path: Path, site: str) -> None:
    """A model for the default shift's fleet (paper, 10 vehicles) whose value reads two priority classes."""
    from wh_rl.fleet import value

    names = value.feature_names(2)
    payload = value.value_payload(value.value_network(len(names)), names, 0.999, {})
    save_model(path, [{"site": site, "map": "paper", "vehicles": 10, "rate": 500.0, "params": FAST,
                       "value": {"weight_s": 1.0, "round": 0, "model": payload}}], {})


@pytest.mark.parametrize("case", BAD_MODELS)
def test_bad_models_are_one_line_and_leave_no_output(case, tmp_path, run_main):
    save_model(tmp_path / "empty.pt", [], {})
    site = site_key(prepare(compose(BUSY)).site.layout)
    model_file(tmp_path / "other.pt", site)
    foreign_value_model(tmp_path / "features.pt", site)
    path, message = BAD_MODELS[case]
    out = run_main(simulate_main, "wh_rl.simulate", "shift.rule=learned", f"shift.model={path(tmp_path)}",
                   f"hydra.run.dir={tmp_path / 'run'}", cwd=ROOT)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 1 and len(lines) == 1, out.stderr
    assert lines[0].startswith(f"wh_rl.simulate: error: shift.model={path(tmp_path)}: ")
    assert message.format(d=tmp_path) in lines[0] and not (tmp_path / "run").exists()


BAD_KEYS = {
    "trials=0": "trials=0: must be at least 1",
    "tardiness_weight=-1": "tardiness_weight=-1.0: must be at least 0",
    "value_rounds=-1": "value_rounds=-1: must be at least 0 (0: no learned value)",
    "value_validation_replications=0": "value_validation_replications=0: must be at least 1",
    "baseline_trials=-1": "baseline_trials=-1: must be at least 0 (0: no tuned baselines among the validated)",
    "baseline_replications=0": "baseline_replications=0: must be at least 1",
    "imitation_epochs=-1": "imitation_epochs=-1: must be at least 0 (0: no imitation)",
    "imitation_noise_s=0": "imitation_noise_s=0.0: must be a positive number",
    "hindsight_seconds=nan": "hindsight_seconds=nan: must be a positive number",
    "value_weights=[0]": "value_weights=[0.0]: must list positive seconds a unit of the value",
    "gamma_per_s=1.5": "gamma_per_s=1.5: must lie in (0, 1]",
    "lmbda=2": "lmbda=2.0: must lie in [0, 1]",
    "terms=[policy.nosuch]": "terms=['policy.nosuch']: must be distinct keys of urgency_weight_s, horizon_s",
    'scenarios=["shift=nosuchmap"]': "scenarios: 'shift=nosuchmap': ",
    "storage=nosuchdb://x": "storage=nosuchdb://x: NoSuchModuleError: ",
}


@pytest.mark.parametrize("override", BAD_KEYS)
def test_bad_keys_are_one_line_and_train_nothing(override, tmp_path, run_main):
    out = run_main(train_main, "wh_rl.train_dispatch", override, f"out={tmp_path / 'd.pt'}",
                   f"sweep={tmp_path / 'sweep'}", f"hydra.run.dir={tmp_path / 'run'}", cwd=ROOT)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 1 and len(lines) == 1, out.stderr
    assert lines[0].startswith("wh_rl.train_dispatch: error: ") and BAD_KEYS[override] in lines[0], lines[0]
    assert not (tmp_path / "d.pt").exists() and not (tmp_path / "sweep" / "jobs").exists()


def test_merge_into_a_file_that_is_no_dispatcher_model_is_one_line_and_leaves_it(tmp_path, run_main):
    foreign = tmp_path / "d.pt"
    torch.save({"kind": "wh_rl.dispatch_value"}, foreign)
    before = foreign.read_bytes()
    out = run_main(train_main, "wh_rl.train_dispatch", "merge=true", f"out={foreign}", f"sweep={tmp_path / 'sweep'}",
                   f"hydra.run.dir={tmp_path / 'run'}", cwd=ROOT)
    assert out.returncode == 1 and out.stderr.strip() == (
        f"wh_rl.train_dispatch: error: out={foreign}: not a dispatcher model; merge=true adds scenarios to one "
        "written by python -m wh_rl.train_dispatch")
    assert foreign.read_bytes() == before and not (tmp_path / "sweep" / "jobs").exists()
