"""wh_rl.study.policy_search: CMA-ES finds the optimum of a toy objective, asks in batches, and a search
kept in a storage goes on where it stopped."""

from __future__ import annotations

import pytest

optuna = pytest.importorskip("optuna", reason="the study extra (pip install -e .[study]) is not installed")
pytest.importorskip("cmaes", reason="the study extra (pip install -e .[study]) is not installed")

from wh_rl.study.policy_search import POLICY_SPACE, cma_search  # noqa: E402

SPACE = {"x": (-1.0, 1.0), "y": (-1.0, 1.0), "z": (0.0, 10.0)}


def bowl(params: list[dict]) -> list[float]:
    """A toy objective with its minimum 0 at x = 0.3, y = -0.2, z = 7."""
    return [(p["x"] - 0.3) ** 2 + (p["y"] + 0.2) ** 2 + ((p["z"] - 7.0) / 10.0) ** 2 for p in params]


def test_cma_es_finds_the_optimum_of_a_toy_objective():
    batches = []

    def evaluate(params):
        batches.append(len(params))
        return bowl(params)

    study = cma_search(evaluate, SPACE, trials=120, batch=6, seed=1)
    best = study.best_params
    assert abs(best["x"] - 0.3) < 0.05 and abs(best["y"] + 0.2) < 0.05 and abs(best["z"] - 7.0) < 0.5
    assert study.best_value < 5e-3
    assert sum(batches) == 120 and set(batches) == {6}  # asked six at a time, every trial told


def test_the_start_is_the_first_trial():
    study = cma_search(bowl, SPACE, trials=3, batch=3, seed=1, start={"x": 0.3, "y": -0.2, "z": 7.0})
    assert study.trials[0].params == {"x": 0.3, "y": -0.2, "z": 7.0} and study.best_value == 0.0


def test_a_stopped_search_goes_on_from_its_storage(tmp_path):
    storage = f"sqlite:///{tmp_path / 'search.db'}"
    first = cma_search(bowl, SPACE, trials=12, batch=4, storage=storage, name="toy", seed=1)
    assert len(first.trials) == 12
    calls = []
    again = cma_search(lambda params: calls.append(len(params)) or bowl(params), SPACE, trials=20, batch=4,
                       storage=storage, name="toy", seed=1)
    assert len(again.trials) == 20 and sum(calls) == 8  # only the 8 it lacked


def test_the_policy_space_is_every_key_of_the_rule():
    from dataclasses import fields

    from wh_rl.config.fleet import PolicyConfig

    policy_keys = {key.split(".", 1)[1] for key in POLICY_SPACE if key.startswith("policy.")}
    # the learned value's weight is chosen on validation by tools/fit_dispatch_value.py, not by CMA-ES
    assert policy_keys == {f.name for f in fields(PolicyConfig)} - {"idle_cost_s", "value_weight_s", "value_model"}
    assert {"urgency_weight_s", "horizon_s", "age_weight"} <= set(POLICY_SPACE)  # the assignment's own weights


def test_every_search_starts_at_rolling_horizon_with_the_other_terms_off():
    from wh_rl.study.policy_search import HUNGARIAN_URGENCY_SPACE, ROLLING_HORIZON_SPACE, clipped, middle

    assert clipped(middle(POLICY_SPACE)) == {"urgency_weight_s": 1000.0, "horizon_s": 80.0, "age_weight": 0.0,
                                             "policy.loaded_weight": 0.0, "policy.slack_weight_s": 0.0,
                                             "policy.slack_scale_s": 300.0, "policy.next_weight": 0.0,
                                             "policy.traffic_weight_s": 0.0}
    assert middle(ROLLING_HORIZON_SPACE) == {"urgency_weight_s": 1000.0, "horizon_s": 80.0}
    assert middle(HUNGARIAN_URGENCY_SPACE) == {"urgency_weight_s": 1000.0}


def test_a_floored_term_below_zero_is_off():
    from wh_rl.study.policy_search import clipped

    assert clipped({"age_weight": -3.5, "policy.slack_weight_s": -1.0, "policy.traffic_weight_s": 2.0,
                    "policy.loaded_weight": -0.5}) == {"age_weight": 0.0, "policy.slack_weight_s": 0.0,
                                                       "policy.traffic_weight_s": 2.0, "policy.loaded_weight": -0.5}


def test_the_objective_weighs_tardiness_as_declared():
    from wh_rl.study.dispatch import objective

    figures = [{"wait_s_p95": 100.0, "weighted_tardiness_s": 2.0}, {"wait_s_p95": 200.0, "weighted_tardiness_s": 0.0}]
    assert objective(figures) == 151.0  # the study's: p95 plus tardiness, each a mean
    assert objective(figures, tardiness_weight=10.0) == 160.0 and objective(figures, tardiness_weight=0.0) == 150.0


def test_what_ships_is_the_lowest_objective_within_the_baselines_tardiness():
    from wh_rl.study.policy_search import tardiness_bound, within

    validated = [{"source": "search", "validation_objective": 100.0, "validation_tardiness_s": 6.0},
                 {"source": "search", "validation_objective": 110.0, "validation_tardiness_s": 2.0},
                 {"source": "rolling_horizon", "validation_objective": 120.0, "validation_tardiness_s": 3.0},
                 {"source": "hungarian_urgency", "validation_objective": 130.0, "validation_tardiness_s": 2.5}]
    bound = tardiness_bound(validated[2:])
    assert bound == 2.5  # the least tardy baseline's
    assert within(validated, bound) == 1  # the lowest objective (100 s) is later than the baselines: not shipped
    assert within(validated, None) == 0 and tardiness_bound([]) is None  # no baselines: no bound
    low = [{**v, "validation_tardiness_s": 0.1 * k} for k, v in enumerate(validated)]
    assert tardiness_bound(low[2:]) == 1.0 and within(low, 1.0) == 0  # both under the goal's floor: no worse
    assert within([{**v, "validation_tardiness_s": 9.0} for v in validated], 2.5) == 0  # none within: the lowest


def test_an_optional_stage_is_kept_only_where_its_paired_interval_excludes_zero():
    from functools import partial

    from scipy import stats

    from wh_rl.study.dispatch import objective
    from wh_rl.study.policy_search import clearly_lower

    weighed = partial(objective, tardiness_weight=10.0)
    base = [{"wait_s_p95": p, "weighted_tardiness_s": 1.0} for p in (100.0, 200.0, 300.0)]
    steady = [{"wait_s_p95": p, "weighted_tardiness_s": 1.0} for p in (90.0, 188.0, 292.0)]  # -10, -12, -8
    half = stats.t.ppf(0.975, 2) * 2.0 / 3 ** 0.5  # the differences' sd is 2: 4.97 s
    assert -10.0 + half < 0 and clearly_lower(weighed, steady, base)
    noisy = [{"wait_s_p95": p, "weighted_tardiness_s": 1.0} for p in (90.0, 205.0, 292.0)]  # -10, +5, -8
    assert weighed(noisy) < weighed(base) and not clearly_lower(weighed, noisy, base)  # lower, within the noise
    later = [{**f, "weighted_tardiness_s": 3.0} for f in steady]  # 20 s of objective more a replication
    assert not clearly_lower(weighed, later, base) and not clearly_lower(weighed, base, base)
    assert clearly_lower(weighed, steady, base, 1.0) and not clearly_lower(weighed, steady, base, 0.5)  # its 1 s late
    with pytest.raises(ValueError):  # not the same streams
        clearly_lower(weighed, steady[:2], base)
