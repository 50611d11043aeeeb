"""tools/fit_dispatch_value.py at toy scale: rounds of TD(λ) on the policy's own shifts, the weight chosen on
validation, a round kept only if it beats the best so far (clearly), the kept model readable by shift.rule=policy, and
bad values refused with one line."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import fit_dispatch_value  # noqa: E402

from wh_rl.config.fleet import PolicyConfig  # noqa: E402
from wh_rl.fleet.simulation import compose, prepare, run  # noqa: E402

TOY = ["--map", "paper", "--vehicles", "3", "--rate", "250", "--hours", "0.2", "--replications", "2",
       "--validation-replications", "2", "--test-replications", "2", "--rounds", "2", "--weights", "10", "100", "--fit-rounds", "5",
       "shift.urgency_weight_s=1000", "shift.horizon_s=80"]


def test_toy_fit(tmp_path):
    out, model = tmp_path / "fit.json", tmp_path / "value.pt"
    assert fit_dispatch_value.main([*TOY, "--sweep", str(tmp_path / "sweep"), "--out", str(out),
                                    "--model", str(model)]) == 0
    result = json.loads(out.read_text())
    assert [sorted(r["validation_objective_by_weight"]) for r in result["rounds"]] == [["10", "100"]] * 2
    best = result["alone_objective"]  # a round is kept only if its best weight beats the best so far (clearly:
    for r in result["rounds"]:  # policy_search.clearly_lower, tested there)
        if r["kept"]:
            assert min(r["validation_objective_by_weight"].values()) < best
            best = min(r["validation_objective_by_weight"].values())
        assert r["states"] > 0 and len(r["td_loss"]) == 5
    assert result["kept"]["objective"] == best
    assert set(result["validation"]) == {"wait_s_p95", "weighted_tardiness_s", "wait_s_mean"}
    assert set(result["held_out"]) == {"alone_objective", "objective", "wait_s_p95", "weighted_tardiness_s",
                                       "wait_s_mean"}
    if result["kept"]["round"] is None:  # no value: the held-out runs are the policy alone's, twice
        assert result["held_out"]["objective"] == result["held_out"]["alone_objective"]
    if result["kept"]["round"] is None:
        assert not model.exists() and result["model"] is None
    else:  # the kept model decides in the policy's assignment
        plan = prepare(compose(["shift=paper", "shift.vehicles=3", "shift.hours=0.1", "shift.replications=1",
                                "shift.rule=policy"]))
        policy = PolicyConfig(value_weight_s=result["kept"]["weight_s"], value_model=str(model))
        (figures,) = run(replace(plan, cfg=replace(plan.cfg, shift=replace(plan.cfg.shift, policy=policy))))[1]
        assert figures["tasks"] > 0


@pytest.mark.parametrize("flag, value, message", [
    ("--rounds", "0", "--rounds 0: must be at least 1"),
    ("--gamma-per-s", "1.5", "--gamma-per-s 1.5: must lie in (0, 1]"),
    ("--lmbda", "-0.1", "--lmbda -0.1: must lie in [0, 1]"),
    ("--weights", "0", "--weights 0: give positive seconds a unit of V"),
])
def test_bad_values_are_one_line(tmp_path, capsys, flag, value, message):
    with pytest.raises(SystemExit) as raised:
        fit_dispatch_value.main([*TOY, flag, value, "--sweep", str(tmp_path / "sweep")])
    assert raised.value.code == 2 and capsys.readouterr().err.splitlines()[-1] == \
        f"fit_dispatch_value.py: error: {message}"
    assert not (tmp_path / "sweep").exists()


def test_a_bad_policy_override_is_one_line(tmp_path, capsys):
    assert fit_dispatch_value.main([*TOY, "shift.policy.value_weight_s=5", "--sweep", str(tmp_path / "sweep")]) == 1
    assert capsys.readouterr().err == ("fit_dispatch_value: shift.policy.value_weight_s=5.0: weighs a learned value: "
                                       "give shift.policy.value_model=<a file of tools/fit_dispatch_value.py>\n")
