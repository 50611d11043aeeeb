"""tools/compare_dispatch.py end to end at toy scale: capacity, tuning on training streams,
scoring on held-out ones with common random numbers, the paired statistics, the report
(wh_rl.study.dispatch_report), the resume from kept jobs, and bad input before any work."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

pytest.importorskip("matplotlib", reason="the plot extra (pip install -e .[plot]) is not installed")
pytest.importorskip("optuna", reason="the study extra (pip install -e .[study]) is not installed")

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "compare_dispatch.py"
sys.path.insert(0, str(ROOT / "tools"))
import compare_dispatch  # noqa: E402

from wh_rl.fleet.learned import save_model, site_key  # noqa: E402
from wh_rl.fleet.simulation import compose, prepare  # noqa: E402
from wh_rl.study import dispatch  # noqa: E402

TOY = ["--maps", "paper", "--fleets", "2", "--loads", "0.5", "0.9", "--rules", "nearest", "hungarian",
       "hungarian_urgency", "learned", "hindsight", "--hindsight-seconds", "0.5", "--hindsight-evaluations", "0",
       "--replications", "3", "--tune-trials", "2", "--tune-replications", "2", "--hours", "0.1",
       "--capacity-replications", "1", "--overload", "600"]

BASELINES_ONLY = ["--rules", "nearest", "hungarian"]
"""For the checks that need no learned model (the checkout's is trained for other fleets than the toy's)."""


def toy_model(path: Path) -> None:
    """A dispatcher model for the toy's fleet: two scenarios, the faster one refit by imitation and with a learned
    value (a random network, weighed by 40 s); the slower one as models before imitation were written."""
    from dataclasses import asdict

    import torch

    from wh_rl.fleet import value
    from wh_rl.train_dispatch import TrainDispatchConfig

    plan = prepare(compose(["shift=paper", "shift.vehicles=2", "shift.replications=1"]))
    names = value.feature_names(len(plan.cfg.shift.priority_shares))
    torch.manual_seed(0)
    payload = value.value_payload(value.value_network(len(names)), names, 0.999, {})
    site = site_key(plan.site.layout)
    save_model(path, [{"site": site, "map": "paper", "vehicles": 2, "rate": 60.0,
                       "params": {"urgency_weight_s": 300.0, "horizon_s": 0.0}},
                      {"site": site, "map": "paper", "vehicles": 2, "rate": 150.0,
                       "search_params": {"urgency_weight_s": 500.0, "horizon_s": 40.0},
                       "params": {"urgency_weight_s": 600.0, "horizon_s": 40.0},
                       "value": {"weight_s": 40.0, "round": 0, "model": payload}}],
               asdict(TrainDispatchConfig(trials=4, replications=2)))


def test_toy_comparison(tmp_path, run_main):
    toy_model(tmp_path / "d.pt")
    args = [*TOY, "--dispatch-model", str(tmp_path / "d.pt"), "--sweep", str(tmp_path / "sweep"),
            "--out", str(tmp_path / "out")]
    run_main(compare_dispatch.main, TOOL, *args, cwd=ROOT, check=True)
    result = json.loads((tmp_path / "out" / "shift.json").read_text())
    assert set(result) == {"setup", "capacity", "tuned", "points"} and "config" not in json.dumps(result["points"])
    (capacity,) = result["capacity"]
    assert (capacity["map"], capacity["vehicles"]) == ("paper", 2) and capacity["tasks_per_hour"] > 0
    assert [(t["load"], set(t["rules"])) for t in result["tuned"]] == [(0.9, {"hungarian_urgency", "rolling_horizon"})]
    points = result["points"]
    assert [(p["load"], p["rate"]) for p in points] == [(load, round(load * capacity["tasks_per_hour"], 1))
                                                        for load in (0.5, 0.9)]
    for point in points:
        rules = point["rules"]
        assert list(rules) == ["nearest", "hungarian", "hungarian_urgency", "learned", "hindsight"]
        counts = {rule: tuple(r["per_replication"]["tasks"]) for rule, r in rules.items()}
        assert len(set(counts.values())) == 1 and len(counts["nearest"]) == 3  # the same arrivals for every rule
        assert rules["hungarian_urgency"]["params"] == result["tuned"][0]["rules"]["hungarian_urgency"]
        starts = dispatch.front(point)
        assert starts[0] == dispatch.best_baseline(point)
        params = rules["hindsight"]["params"]
        assert {k: params[k] for k in ("starts", "seconds", "evaluations")} == {
            "starts": {r: rules[r]["params"] for r in starts}, "seconds": 0.5, "evaluations": 0}
        assert sum(params["chosen"].values()) == 3 and set(params["chosen"]) <= {"plan", *rules} - {"learned"}  # baselines only
        # the point-level choice: both means at most t times the lowest of any baseline's (a baseline's runs are
        # options, so t <= 1 wherever one baseline is lowest on both; learned's runs are not options)
        means = {rule: np.array([np.mean([v or 0.0 for v in r["per_replication"][key]])
                                 for key in ("wait_s_p95", "weighted_tardiness_s")]) for rule, r in rules.items()}
        lowest = np.min([m for rule, m in means.items() if rule in dispatch.BASELINES], axis=0)
        assert (means["hindsight"] <= params["t"] * lowest + 1e-9).all()
        if any((m <= lowest).all() for rule, m in means.items() if rule in dispatch.BASELINES):
            assert params["t"] <= 1 + 1e-9
    # the ablation: the policy at the search's start, with the searched parameters, with imitation's, with its value
    low, high = points  # at 75 and 135/h: the nearest scenario of the low one (60/h) has no value, the high one's has
    for point in points:
        assert list(point["ablation"]) == ["cost_only", "policy_search", "imitation", "values"]
        assert point["ablation"]["cost_only"]["params"] == {
            "urgency_weight_s": 1000.0, "horizon_s": 80.0, "age_weight": 0.0, "policy.loaded_weight": 0.0,
            "policy.slack_weight_s": 0.0, "policy.slack_scale_s": 300.0, "policy.next_weight": 0.0,
            "policy.traffic_weight_s": 0.0}
        assert point["ablation"]["values"]["per_replication"] == point["rules"]["learned"]["per_replication"]
        assert point["ablation"]["cost_only"]["per_replication"]["tasks"] == point["rules"]["nearest"]["per_replication"]["tasks"]
    for stage in ("policy_search", "imitation"):  # no value, no imitation: the learned row's decisions
        assert low["ablation"][stage]["per_replication"] == low["rules"]["learned"]["per_replication"]
    assert (low["ablation"]["values"]["params"], high["ablation"]["values"]["params"]) == \
        ({"value_weight_s": 0.0}, {"value_weight_s": 40.0})
    assert high["ablation"]["policy_search"]["params"] == {"urgency_weight_s": 500.0, "horizon_s": 40.0}
    assert high["ablation"]["imitation"]["params"] == {"urgency_weight_s": 600.0, "horizon_s": 40.0}
    assert high["ablation"]["policy_search"]["per_replication"] != high["rules"]["learned"]["per_replication"]
    assert high["ablation"]["imitation"]["per_replication"] != high["ablation"]["policy_search"]["per_replication"]
    # the paired difference and its 95 % t interval, by hand
    point = points[1]
    a = np.array(point["rules"]["hungarian"]["per_replication"]["wait_s_p95"])
    b = np.array(point["rules"]["nearest"]["per_replication"]["wait_s_p95"])
    mu, half, relative = dispatch.compare(point, "hungarian", "nearest", "wait_s_p95")
    d = a - b
    assert mu == pytest.approx(d.mean()) and relative == pytest.approx(d.mean() / b.mean())
    assert half == pytest.approx(stats.t.ppf(0.975, 2) * d.std(ddof=1) / math.sqrt(3))
    markdown = (tmp_path / "out" / "shift.md").read_text()
    for heading in ("## Capacity", "## Tuned weights", "## Findings", "## Room: the gap to hindsight",
                    "### paper, 2 vehicles, load 0.9: every rule's gap", "## Sustained arrival rates",
                    "## paper, 2 vehicles"):
        assert heading in markdown
    assert "  - hungarian_urgency" not in markdown  # a baseline is not compared with the best baseline
    assert "  - learned against " in markdown and "## Goals (learned)" in markdown
    assert "learned sustains" in markdown and "## Ablation (learned)" in markdown
    assert (f"Budgets: each tuned baseline 2 TPE trials × 2 training streams a point (objective p95 wait + weighted "
            f"tardiness); {tmp_path / 'd.pt'} (2 scenarios) 4 CMA-ES trials × 2 training streams a scenario over "
            "urgency_weight_s, horizon_s, age_weight, policy.slack_weight_s, the best 3 on 30 validation streams "
            "beside its start and the tuned baselines' weights (8 TPE trials × 5 training streams; what ships no "
            "later than they on validation) and the training-best parameters of its map and fleet's other scenarios "
            "(objective p95 wait + 10 × weighted tardiness), then imitation of the hindsight plans of its training "
            "streams (20 epochs, 5 s a plan; kept where it validates clearly lower), then 2 rounds of its learned value (θ "
            "from 0.03, 0.1, 0.3, 1, 3 s on 10 validation streams).") in markdown
    assert markdown.count("| paper | 2 | 0.") >= 2  # an ablation row a point
    assert (tmp_path / "out" / "shift_wait.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    jobs = sorted((tmp_path / "sweep" / "jobs").iterdir())
    stamps = [p.stat().st_mtime_ns for p in jobs]
    run_main(compare_dispatch.main, TOOL, *args, cwd=ROOT, check=True)  # a rerun reads every job back
    assert [p.stat().st_mtime_ns for p in sorted((tmp_path / "sweep" / "jobs").iterdir())] == stamps
    again = json.loads((tmp_path / "out" / "shift.json").read_text())
    # the tuning studies go on from their storage (every trial told), so only scoring looks jobs up again
    assert again["points"] == points and again["setup"]["reused"] == again["setup"]["job_count"] < len(jobs)
    assert "this report was written from jobs earlier runs computed" in (tmp_path / "out" / "shift.md").read_text()
    assert "this run took" in markdown and "written from jobs earlier runs" not in markdown
    assert (tmp_path / "sweep" / "optuna.journal").is_file()
    assert result["setup"]["reused"] == 0


def test_bad_input_is_refused_before_any_work(tmp_path, run_main):
    (tmp_path / "out.md").write_text("a file")
    as_file = run_main(compare_dispatch.main, TOOL, "--out", tmp_path / "out.md", "--sweep", tmp_path / "sweep", cwd=ROOT)
    assert as_file.returncode == 1 and as_file.stderr == (
        f"compare_dispatch: --out {tmp_path / 'out.md'} is a file; it names the folder for shift.md, shift.json and "
        "the plot\n")
    bad = run_main(compare_dispatch.main, TOOL, *TOY, "--sweep", tmp_path / "sweep", "--out", tmp_path / "o",
                   "shift.urgency_weight_s=-1", cwd=ROOT)
    assert bad.returncode == 1
    assert bad.stderr == "compare_dispatch: shift.urgency_weight_s=-1.0: must be a number of seconds in [0, 86400]\n"
    missing = run_main(compare_dispatch.main, TOOL, *TOY, "--dispatch-model", tmp_path / "no.pt",
                       "--sweep", tmp_path / "sweep", "--out", tmp_path / "o", cwd=ROOT)
    assert missing.returncode == 1 and "model not found" in missing.stderr
    alone = run_main(compare_dispatch.main, TOOL, *TOY, "--rules", "learned", "--sweep", tmp_path / "sweep", cwd=ROOT)
    assert alone.returncode == 1 and alone.stderr.startswith("compare_dispatch: --rules learned: name at least one baseline")
    unknown = run_main(compare_dispatch.main, TOOL, *TOY, "--maps", "nosuchmap", "--sweep", tmp_path / "sweep", cwd=ROOT)
    assert unknown.returncode == 1 and unknown.stderr == "compare_dispatch: In 'simulate': Could not find 'shift/nosuchmap'\n"
    assert not (tmp_path / "sweep").exists() and not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag, value, message", [
    ("--hindsight-seconds", "0", "--hindsight-seconds 0: give the solver's seconds a replication, in (0, 3600]"),
    ("--hindsight-evaluations", "-2", "--hindsight-evaluations -2: give the executed plans a replication, "
                                      "in [0, 1000]"),
    ("--jobs", "0", "--jobs 0: give at least one process"),
])
def test_bad_engine_values_are_one_line(tmp_path, run_main, flag, value, message):
    result = run_main(compare_dispatch.main, TOOL, *TOY, flag, value, "--sweep", tmp_path / "sweep", cwd=ROOT)
    assert result.returncode == 2 and result.stderr.splitlines()[-1] == f"compare_dispatch.py: error: {message}"
    assert not (tmp_path / "sweep").exists()


def test_a_bad_storage_or_cluster_is_refused_before_any_work(tmp_path, run_main, monkeypatch):
    from wh_rl.common import engine

    storage = run_main(compare_dispatch.main, TOOL, *TOY, *BASELINES_ONLY, "--storage", "nosuchdb://x", "--sweep",
                       tmp_path / "sweep", cwd=ROOT)
    assert storage.returncode == 1 and storage.stderr.startswith("compare_dispatch: --storage nosuchdb://x: ")
    assert len(storage.stderr.splitlines()) == 1
    monkeypatch.setattr(engine, "CONNECT_SECONDS", 1)
    cluster = run_main(compare_dispatch.main, TOOL, *TOY, *BASELINES_ONLY, "--cluster", "tcp://127.0.0.1:9", "--sweep",
                       tmp_path / "sweep2", cwd=ROOT)
    assert cluster.returncode == 1 and len(cluster.stderr.splitlines()) == 1
    assert cluster.stderr.startswith("compare_dispatch: --cluster tcp://127.0.0.1:9: no Dask scheduler answered")
    assert not (tmp_path / "sweep2").exists()
