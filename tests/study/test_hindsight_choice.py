"""wh_rl.study.hindsight_choice: the point-level choice of one executed plan a replication, worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from wh_rl.study.hindsight_choice import choose_plans, hindsight_row


def figures(p95: float, late: float | None, mean: float = 10.0) -> dict:
    return {"wait_s_p95": p95, "weighted_tardiness_s": late, "wait_s_mean": mean}


def test_the_choice_spends_one_replications_slack_on_another():
    """Rules A (100, 2) and B (130, 1.2) on both replications: the lowest means are (100, 1.2). The job's own plans,
    (90, 2) and (95, 1.5), are at 1.75 s of tardiness on average; of the 16 choices from the fronts and the runs,
    (90, 2) with (103, 0) has means (96.5, 1.0): t = max(96.5 / 100, 1.0 / 1.2) = 0.965, the least (the next,
    (99, 0.5) with (95, 1.5), has 0.97)."""
    job = [{**figures(90.0, 2.0, 11.0), "front": [figures(90.0, 2.0, 11.0), figures(99.0, 0.5, 12.0)]},
           {**figures(95.0, 1.5, 13.0), "front": [figures(95.0, 1.5, 13.0), figures(103.0, 0.0, 14.0)]}]
    online = {"A": [figures(100.0, 2.0), figures(100.0, 2.0)], "B": [figures(130.0, 1.2), figures(130.0, 1.2)]}
    row = hindsight_row(job, online, ("wait_s_p95", "weighted_tardiness_s", "wait_s_mean"))
    assert np.mean([f["weighted_tardiness_s"] for f in job]) > 1.2  # one replication at a time: above B
    assert row["per_replication"] == {"wait_s_p95": [90.0, 103.0], "weighted_tardiness_s": [2.0, 0.0],
                                      "wait_s_mean": [11.0, 14.0]}
    assert row["chosen"] == {"plan": 2} and row["t"] == pytest.approx(0.965) and row["front_plans"] == 2.0


def test_a_rules_run_is_chosen_where_it_is_the_better_plan_and_a_zero_target_is_met_exactly():
    """Rule B has no tardiness on either replication: the choice must have none. On the second replication the
    job's plans are all late, so B's run (110, 0) is taken; t = (80 + 110) / 2 / 100 = 0.95 (A's p95 100 the
    lowest)."""
    job = [{**figures(80.0, 0.0), "front": [figures(80.0, 0.0)]},
           {**figures(70.0, 3.0), "front": [figures(70.0, 3.0), figures(75.0, 0.4)]}]
    online = {"A": [figures(100.0, 0.5), figures(100.0, 0.5)], "B": [figures(120.0, None), figures(110.0, 0.0)]}
    row = hindsight_row(job, online, ("wait_s_p95", "weighted_tardiness_s"))
    assert row["per_replication"] == {"wait_s_p95": [80.0, 110.0], "weighted_tardiness_s": [0.0, 0.0]}
    assert row["chosen"] == {"plan": 1, "B": 1} and row["t"] == pytest.approx(0.95)


def test_a_job_kept_without_a_front_chooses_from_its_plan_and_the_runs():
    job = [figures(90.0, 0.0), figures(140.0, 0.0)]  # an older job's figures: no front
    online = {"A": [figures(100.0, 0.0), figures(100.0, 0.0)]}
    row = hindsight_row(job, online, ("wait_s_p95",))
    assert row["per_replication"] == {"wait_s_p95": [90.0, 100.0]} and row["chosen"] == {"plan": 1, "A": 1}
    assert row["t"] == pytest.approx(0.95) and row["front_plans"] == 0.0


def test_a_run_with_the_figures_of_the_jobs_plan_counts_as_the_jobs():
    """Where the job's plan is a rule's run (the search found nothing better), the choice is the job's."""
    job = [figures(90.0, 0.0), figures(100.0, 0.0)]
    online = {"A": [figures(95.0, 0.0), figures(100.0, 0.0)], "B": [figures(120.0, 0.0), figures(100.0, 0.0)]}
    row = hindsight_row(job, online, ("wait_s_p95",))
    assert row["chosen"] == {"plan": 2} and row["t"] == pytest.approx(95.0 / 97.5)


def test_of_the_choices_at_the_least_t_the_lower_sum_is_taken():
    """Both choices have t = 1 (the p95 binds); the second has half the tardiness."""
    chosen, t = choose_plans([np.array([[100.0, 1.0], [100.0, 0.5]])], np.array([100.0, 1.0]))
    assert chosen == [1] and t == pytest.approx(1.0)


def test_no_option_is_refused():
    with pytest.raises(ValueError, match="^choose_plans: every replication needs at least one option$"):
        choose_plans([np.array([[1.0, 0.0]]), np.zeros((0, 2))], np.array([1.0, 0.0]))
