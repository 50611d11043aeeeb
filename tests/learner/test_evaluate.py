"""python -m wh_rl.evaluate on a freshly trained smoke checkpoint."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from wh_rl.evaluate import main as evaluate_main


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("smoke")
    subprocess.run(
        [sys.executable, "-m", "wh_rl.train", "experiment=smoke", "train.progress=false", "train.replications=50",
         "eval.at_end=false", f"hydra.run.dir={run}"],
        check=True, capture_output=True,
    )
    return run


@pytest.fixture
def evaluate(run_main):
    """``python -m wh_rl.evaluate *args``, in this process (``run_main``: no Python start per call); the
    command line itself is the sweep test's."""
    return lambda *args: run_main(evaluate_main, "wh_rl.evaluate", *args)


def test_eval_json_table_and_baselines_on_the_same_scenarios(smoke_run, tmp_path, evaluate):
    outputs = []
    for name in ("a", "b"):
        out = evaluate(f"checkpoint={smoke_run}", "replications=200", "seed=7", f"hydra.run.dir={tmp_path / name}")
        assert out.returncode == 0, out.stderr
        outputs.append(json.loads((tmp_path / name / "eval.json").read_text()))
    assert outputs[0] == outputs[1]  # same seed, same scenarios, same greedy policy
    report = outputs[0]["2"]
    assert set(report) == {"0", "5", "10", "15", "no_selection", "mean_steps", "replications", "blocks"}
    assert (report["replications"], report["blocks"]) == (200, 2)
    assert all(set(report[ft]) == {"mean", "std"} for ft in ("0", "5", "10", "15"))
    baselines = json.loads((tmp_path / "a" / "baselines.json").read_text())
    assert baselines["shortest_path"]["2"]["0"] == {"mean": 100.0, "std": 0.0}
    assert baselines["shortest_path"]["2"]["no_selection"] == 0.0
    assert 40.0 < baselines["random"]["2"]["0"]["mean"] < 75.0
    table = (tmp_path / "a" / "table1.md").read_text()
    assert "| 0 ft |" in table and "89.76 (1.44)" in table and "shortest_path" in table


def test_a_sweep_job_with_a_missing_checkpoint_does_not_stop_the_others(smoke_run, tmp_path):
    out = subprocess.run([sys.executable, "-m", "wh_rl.evaluate", "-m", f"checkpoint=/no/such/run,{smoke_run}",
                          "replications=100", f"hydra.sweep.dir={tmp_path}"], capture_output=True, text=True)
    error = "wh_rl.evaluate: error: /no/such/run: checkpoint not found"
    assert out.returncode == 1
    assert out.stderr.count(error) == 1 and "Traceback" not in out.stderr, out.stderr  # when it failed
    assert out.stderr.splitlines()[-1] == "wh_rl.evaluate: 1 of 2 sweep jobs failed (#0); each error is above"
    assert not (tmp_path / "0" / "eval.json").exists()
    assert json.loads((tmp_path / "1" / "eval.json").read_text())["2"]["replications"] == 100


def test_other_task_count_and_errors(smoke_run, tmp_path, evaluate):
    out = evaluate(f"checkpoint={smoke_run}", "task_count=3", "replications=100", f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stderr
    assert list(json.loads((tmp_path / "eval.json").read_text())) == ["3"]
    missing = evaluate("checkpoint=/no/such/run", f"hydra.run.dir={tmp_path / 'x'}")
    assert missing.returncode == 1 and "/no/such/run: checkpoint not found" in missing.stderr
    assert "Traceback" not in missing.stderr and not (tmp_path / "x").exists()
    partial = evaluate(f"checkpoint={smoke_run}", "replications=150", f"hydra.run.dir={tmp_path / 'y'}")
    assert partial.returncode == 1 and "replications=150: must be a multiple of block_size=100" in partial.stderr
    unset = evaluate(f"hydra.run.dir={tmp_path / 'z'}")
    assert unset.returncode == 1 and "checkpoint" in unset.stderr and "Traceback" not in unset.stderr
    if not torch.cuda.is_available():
        no_gpu = evaluate(f"checkpoint={smoke_run}", "device=cuda", f"hydra.run.dir={tmp_path / 'g'}")
        assert no_gpu.returncode == 1 and "Traceback" not in no_gpu.stderr
        assert "device='cuda': no CUDA device is available (use device=cpu or device=auto)" in no_gpu.stderr


def test_trace_replications_records_the_first_batches_without_changing_results(smoke_run, tmp_path, evaluate):
    from wh_rl.traces.reader import check_trace, read_trace

    plain = evaluate(f"checkpoint={smoke_run}", "replications=200", "seed=3", f"hydra.run.dir={tmp_path / 'plain'}")
    traced = evaluate(f"checkpoint={smoke_run}", "replications=200", "seed=3", "trace.replications=100",
                      f"hydra.run.dir={tmp_path / 'traced'}")
    assert plain.returncode == 0 and traced.returncode == 0, traced.stderr
    assert (tmp_path / "plain" / "eval.json").read_text() == (tmp_path / "traced" / "eval.json").read_text()
    assert not (tmp_path / "plain" / "traces").exists()
    trace = read_trace(tmp_path / "traced" / "traces" / "eval.mcap")
    assert len(trace.replications) == 100
    assert check_trace(trace) == []


def test_revisit_fallback_is_its_own_row_and_only_adds_selections(smoke_run, tmp_path, evaluate):
    runs = {name: evaluate(f"checkpoint={smoke_run}", "replications=200", "seed=5", *extra,
                           f"hydra.run.dir={tmp_path / name}")
            for name, extra in (("greedy", ()), ("fallback", ("revisit_fallback=true",)))}
    assert all(out.returncode == 0 for out in runs.values()), runs["fallback"].stderr
    greedy, fallback = (json.loads((tmp_path / name / "eval.json").read_text())["2"] for name in runs)
    assert fallback.pop("revisit_fallback") is True and "revisit_fallback" not in greedy
    # a search the greedy policy ends at a task never revisits a frame stack, so it plays the same
    assert all(fallback[ft]["mean"] >= greedy[ft]["mean"] for ft in ("0", "5", "10", "15"))
    assert fallback["no_selection"] < greedy["no_selection"]  # the untrained smoke policy loops often
    assert (tmp_path / "greedy" / "baselines.json").read_text() == (tmp_path / "fallback" / "baselines.json").read_text()
    assert "| within (2 tasks) | DQN + revisit fallback | paper |" in (tmp_path / "fallback" / "table1.md").read_text()
    traced = evaluate(f"checkpoint={smoke_run}", "revisit_fallback=true", "trace.replications=100",
                      f"hydra.run.dir={tmp_path / 'traced'}")
    assert traced.returncode == 1 and "Traceback" not in traced.stderr
    assert "trace.replications=100: traces record the greedy policy; drop revisit_fallback=true" in traced.stderr


def test_precision_plays_the_model_in_another_precision_and_marks_it(smoke_run, tmp_path, evaluate):
    from wh_rl.learner.checkpoint import load_checkpoint

    assert load_checkpoint(smoke_run / "checkpoint.pt")["config"]["model"]["precision"] == "fp32"
    runs = {name: evaluate(f"checkpoint={smoke_run}", "replications=100", "seed=5", *extra, f"hydra.run.dir={tmp_path / name}")
            for name, extra in (("own", ()), ("fp32", ("precision=fp32",)), ("bf16", ("precision=bf16",)))}
    assert all(out.returncode == 0 for out in runs.values()), runs["bf16"].stderr
    own, fp32, bf16 = (json.loads((tmp_path / name / "eval.json").read_text())["2"] for name in runs)
    assert "precision" not in own  # the model's own precision: the figures a report pins, unmarked
    assert fp32.pop("precision") == "fp32" and fp32 == own  # the one it trained in: the same play
    assert bf16.pop("precision") == "bf16" and set(bf16) == set(own)
    assert "| within (2 tasks) | DQN (ours) in bf16 | paper |" in (tmp_path / "bf16" / "table1.md").read_text()
    bad = evaluate(f"checkpoint={smoke_run}", "precision=fp16", f"hydra.run.dir={tmp_path / 'bad'}")
    assert bad.returncode == 1 and "Traceback" not in bad.stderr
    assert "precision='fp16': must be fp32, bf16 or auto (or left out: the model's own)" in bad.stderr


@pytest.mark.parametrize("task_count", [2, 3, 4])
def test_shipped_model_reproduces_its_committed_evaluation(task_count, tmp_path, evaluate):
    """models/paper-<k>tasks.pt, evaluated as tools/reproduce_table1.py did for its check, gives
    exactly the committed numbers (docs/results/table1_check.json)."""
    root = Path(__file__).resolve().parents[2]
    committed = json.loads((root / "docs" / "results" / "table1_check.json").read_text())
    out = evaluate(f"checkpoint={root / 'models' / f'paper-{task_count}tasks.pt'}",
                   f"replications={committed['replications']}", f"seed={committed['seed']}", f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "eval.json").read_text()) == {str(task_count): committed["eval"][str(task_count)]}
    # the baselines' known values on these seeded scenarios
    baselines = json.loads((tmp_path / "baselines.json").read_text())
    assert baselines == {rule: {str(task_count): by_count[str(task_count)]}
                         for rule, by_count in committed["baselines"].items()}
    assert baselines["shortest_path"][str(task_count)]["0"] == {"mean": 100.0, "std": 0.0}
