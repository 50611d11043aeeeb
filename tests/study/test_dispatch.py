"""wh_rl.study.dispatch: a job's key (its overrides and the content of the model file it names), the 95 %
t interval, the paired difference, the best baseline, the hindsight job's candidates and the sustained rate, each
and the learned dispatcher's goal check, worked out by hand."""

from __future__ import annotations

import math

import pytest

from wh_rl.study.dispatch import (
    best_baseline,
    compare,
    front,
    goal_check,
    hindsight_overrides,
    interval,
    job_key,
    objective,
    sustained,
)


def test_a_jobs_key_is_its_overrides_in_any_order_and_its_models_content(tmp_path):
    assert job_key(["a=1", "b=2"]) == job_key(["b=2", "a=1"]) != job_key(["a=1", "b=3"])
    model = tmp_path / "d.pt"
    model.write_bytes(b"one")
    first = job_key([f"shift.model={model}"])
    model.write_bytes(b"two")  # a retrained model is a new job
    assert job_key([f"shift.model={model}"]) != first and len(first) == 16
    value = job_key([f"shift.policy.value_model={model}"])
    model.write_bytes(b"three")  # so is a refit value model
    assert job_key([f"shift.policy.value_model={model}"]) != value


def test_a_learned_job_without_a_model_is_keyed_by_the_default_models_content(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # models/dispatch.pt from the working directory first
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "dispatch.pt").write_bytes(b"one")
    first = job_key(["shift.rule=learned"])
    (tmp_path / "models" / "dispatch.pt").write_bytes(b"two")  # retrained: the old runs are not reused
    assert job_key(["shift.rule=learned"]) != first
    assert job_key(["shift.rule=nearest"]) == job_key(["shift.rule=nearest"])  # other rules read no model


def test_interval_and_the_paired_difference_by_hand():
    mean, half = interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(4.302652729911275 * 1.0 / math.sqrt(3))  # t(0.975, 2) * s / sqrt(n)
    assert interval([5.0]) == (5.0, 0.0)
    point = {"rules": {"a": {"per_replication": {"wait_s_p95": [10.0, 12.0, None]}},
                       "b": {"per_replication": {"wait_s_p95": [8.0, 8.0, 9.0]}}}}
    mu, half, relative = compare(point, "a", "b", "wait_s_p95")  # pairs where both have the figure: 2, 4
    assert (mu, relative) == (3.0, pytest.approx(3.0 / (25.0 / 3))) and half == pytest.approx(12.706204736)  # s = sqrt 2, n = 2


def test_the_best_baseline_is_the_lowest_tardiness_then_p95_and_sustained_rates():
    figures = {"nearest": ([5.0, 5.0], [100.0, 120.0]), "fcfs": ([0.0, 0.0], [300.0, 280.0]),
               "hungarian": ([0.0, 0.0], [200.0, 220.0]), "learned": ([0.0, 0.0], [1.0, 1.0])}
    point = {"rules": {rule: {"per_replication": {"weighted_tardiness_s": wt, "wait_s_p95": p95}}
                       for rule, (wt, p95) in figures.items()}}
    assert best_baseline(point) == "hungarian"  # learned is not a baseline
    rules = {"x": {"per_replication": {"tasks_per_hour": [90.0, 80.0], "tasks": [100.0, 100.0]}}}
    assert sustained(rules, 1.0) == {"x": False}  # 85 % of the arrivals delivered within the window
    assert sustained(rules, 1.1) == {"x": True}  # 93.5 %
    assert objective([{"wait_s_p95": 100.0, "weighted_tardiness_s": 2.0}, {"wait_s_p95": 50.0,
                                                                          "weighted_tardiness_s": None}]) == 77.0
    # the mean of each figure over the replications that have it: 2 + (100 + 50) / 2


def test_hindsights_candidates_are_the_baselines_no_other_beats_on_both_figures():
    figures = {"nearest": ([5.0, 5.0], [100.0, 120.0]),  # the lowest p95: on the front
               "fcfs": ([0.0, 0.0], [300.0, 280.0]),  # beaten by hungarian on p95 at the same tardiness
               "hungarian": ([0.0, 0.0], [200.0, 220.0]),  # the best baseline
               "rolling_horizon": ([1.0, 2.0], [150.0, 150.0]),  # between the two: on the front
               "priority_nearest": ([6.0, 6.0], [100.0, 120.0]),  # beaten by nearest on tardiness
               "learned": ([0.0, 0.0], [1.0, 1.0])}  # not a baseline
    point = {"rules": {rule: {"per_replication": {"weighted_tardiness_s": wt, "wait_s_p95": p95}}
                       for rule, (wt, p95) in figures.items()},
             "weights": {"rolling_horizon": {"urgency_weight_s": 847.3, "horizon_s": 77.5}}}
    assert front(point) == ["hungarian", "nearest", "rolling_horizon"]

    class Args:
        hindsight_seconds, hindsight_evaluations = 5.0, 0
    assert hindsight_overrides(Args, point) == [
        "shift.rule=hindsight", "shift.hindsight_starts=[{rule:hungarian},{rule:nearest},"
        "{rule:rolling_horizon,urgency_weight_s:847.3,horizon_s:77.5}]", "shift.hindsight_seconds=5"]
    Args.hindsight_evaluations = 12
    assert hindsight_overrides(Args, point)[-2:] == ["shift.hindsight_seconds=5", "shift.hindsight_evaluations=12"]


def test_the_reports_command_leaves_out_the_machines_folders():
    from wh_rl.study.dispatch_report import portable

    assert portable("--jobs 2 --sweep /root/s/sweep --out=/root/s/out --hindsight-evaluations 12") == \
        "--jobs 2 --hindsight-evaluations 12"
    assert portable("--maps paper 'shift.hours=0.5'") == "--maps paper shift.hours=0.5"


def _goal_point(learned_p95, learned_late, hindsight_p95=(80.0, 88.0, 96.0, 104.0)):
    """hungarian_urgency the best baseline (no tardiness; fcfs has less p95 but is late), hindsight 20 % below it."""
    figures = {"hungarian_urgency": ([100.0, 110.0, 120.0, 130.0], [0.0] * 4),
               "fcfs": ([90.0, 95.0, 100.0, 105.0], [2.0] * 4), "learned": (learned_p95, learned_late),
               "hindsight": (list(hindsight_p95), [0.0] * 4)}
    return {"rules": {rule: {"per_replication": {"wait_s_p95": list(p95), "weighted_tardiness_s": list(late)}}
                      for rule, (p95, late) in figures.items()}}


def test_the_goal_at_high_load_is_the_smaller_of_ten_percent_and_half_the_hindsight_gap():
    hu = [100.0, 110.0, 120.0, 130.0]
    check = goal_check(_goal_point([0.85 * v for v in hu], [0.5] * 4), "learned", 1.0)
    assert check["best_baseline"] == "hungarian_urgency" and check["level"] == pytest.approx(0.975)  # 2 baselines
    assert check["hindsight_gap"] == pytest.approx(0.2) and check["needed"] == pytest.approx(0.1)
    assert check["wait_s_p95"]["mean"] == pytest.approx(-17.25) and check["wait_s_p95"]["relative"] == \
        pytest.approx(-0.15)
    assert check["weighted_tardiness_s"]["met"] and check["met"]  # 0.5 s against 0: both under a second
    short = goal_check(_goal_point([0.95 * v for v in hu], [0.0] * 4), "learned", 1.0)
    assert not short["wait_s_p95"]["met"] and not short["met"]  # 5 % lower, the interval below 0, but 10 % needed
    near = goal_check(_goal_point([0.95 * v for v in hu], [0.0] * 4, [94.0, 103.4, 112.8, 122.2]), "learned", 0.95)
    assert near["hindsight_gap"] == pytest.approx(0.06) and near["needed"] == pytest.approx(0.03) and near["met"]
    late = goal_check(_goal_point([0.85 * v for v in hu], [3.0, 3.5, 2.5, 3.0]), "learned", 1.0)
    assert late["wait_s_p95"]["met"] and not late["weighted_tardiness_s"]["met"] and not late["met"]
    assert late["weighted_tardiness_s"]["relative"] is None  # against no tardiness at all


def test_the_goal_at_lower_load_is_no_worse_on_either_figure():
    hu = [100.0, 110.0, 120.0, 130.0]
    assert goal_check(_goal_point(hu, [0.0] * 4), "learned", 0.5)["met"]  # equal: no worse
    worse = goal_check(_goal_point([v + 5.0 for v in hu], [0.0] * 4), "learned", 0.85)
    assert worse["needed"] == 0.0 and not worse["wait_s_p95"]["met"] and worse["weighted_tardiness_s"]["met"]
    noisy = goal_check(_goal_point([v + d for v, d in zip(hu, (9.0, -7.0, 8.0, -6.0))], [0.0] * 4), "learned", 0.85)
    assert noisy["wait_s_p95"]["mean"] == pytest.approx(1.0) and noisy["met"]  # higher, but not beyond the interval
