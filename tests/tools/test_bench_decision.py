"""tools/bench_decision.py refuses what it cannot time with one message, before timing anything."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from test_selector import always_down_checkpoint

from wh_rl.learner.checkpoint import save_checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import bench_decision  # noqa: E402


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    return save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())


def run(monkeypatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", ["bench_decision.py", *args])
    bench_decision.main()


@pytest.mark.parametrize("args, message", [
    (["--batch", "0"], "argument --batch: 0: must be at least 1"),
    (["--decisions", "-5"], "argument --decisions: -5: must be at least 1"),
    (["--batch", "30"], "--decisions 500 is not a multiple of --batch 30"),
])
def test_counts_it_cannot_time_are_usage_errors(monkeypatch, capsys, checkpoint, args, message):
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, "--checkpoint", str(checkpoint), *args)
    assert stop.value.code == 2 and capsys.readouterr().err.splitlines()[-1] == f"bench_decision.py: error: {message}"


def test_a_missing_checkpoint_and_too_many_tasks_are_named(monkeypatch, tmp_path, checkpoint):
    with pytest.raises(SystemExit, match=f"^bench_decision: {tmp_path / 'gone'}: checkpoint not found$"):
        run(monkeypatch, "--checkpoint", str(tmp_path / "gone"))
    with pytest.raises(SystemExit, match=r"^bench_decision: .*small\.yaml: task_count=999 needs more than 999 task candidates"):
        run(monkeypatch, "--checkpoint", str(checkpoint), "--task-count", "999")


def test_the_field_librarys_search_gives_the_exact_distances():
    import numpy as np
    from scipy.sparse.csgraph import shortest_path

    from wh_rl.config import Config
    from wh_rl.warehouse.factory import make_env
    from wh_rl.warehouse.maps import load_layout
    from wh_rl.warehouse.oracle import pathway_graph, shortest_distances

    layout = load_layout("paper")
    scenarios = make_env(Config(task_count=4), num_envs=200, seed=3).reset()
    vehicles, tasks = scenarios["vehicle_position"], scenarios["task_positions"]
    graph = pathway_graph(layout.pathway)
    sources = (vehicles[:, 0] * layout.width + vehicles[:, 1]).numpy()
    targets = (tasks[..., 0] * layout.width + tasks[..., 1]).numpy()
    exact = shortest_distances(layout, vehicles, tasks).numpy()
    assert np.array_equal(np.take_along_axis(shortest_path(graph, directed=False, unweighted=True, indices=sources), targets, 1), exact)
    nearest = bench_decision.csgraph_nearest(graph, layout.width, vehicles, tasks)
    assert np.array_equal(exact[np.arange(200), nearest], exact.min(1))


def test_variants_compile_what_each_network_runs():
    """A planner's walk calls its encoder and head, so those are compiled; any other network whole."""
    from torch._dynamo.eval_frame import OptimizedModule

    from wh_rl.config import compose_config
    from wh_rl.learner.models import make_actor
    from wh_rl.warehouse.factory import make_env

    for experiment, compiled in (("generalize", ("encoder", "head")), ("smoke", ())):
        cfg = compose_config([f"experiment={experiment}", "layout.generator.count=2", "device=cpu"]
                             if experiment == "generalize" else [f"experiment={experiment}", "device=cpu"])
        actor = make_actor(cfg, make_env(cfg, num_envs=1))
        bench_decision._compile_networks(actor)
        network = actor.module[0].module
        if compiled:
            assert all(isinstance(getattr(network, name), OptimizedModule) for name in compiled)
            assert not isinstance(network, OptimizedModule)
        else:
            assert isinstance(network, OptimizedModule)
