"""Layouts never seen in training: the held-out suite (wh_rl.warehouse.suite), env.frame and evaluation on other
maps (wh_rl.learner.evaluation)."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest

from wh_rl.config import (
    HELDOUT_SEEDS,
    LARGE_SEEDS,
    LONG_SEEDS,
    RESERVED_SEEDS,
    Config,
    ConfigError,
    EnvConfig,
    EvaluateConfig,
    EvaluateTraceConfig,
    GeneratorConfig,
    LayoutConfig,
)
from wh_rl.evaluate import main as evaluate_main
from wh_rl.learner.evaluation import evaluate_checkpoint, evaluate_suite
from wh_rl.train import main as train_main
from wh_rl.warehouse.factory import input_frame, make_env
from wh_rl.warehouse.generator import generate_layout
from wh_rl.warehouse.layout import LayoutError
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.suite import heldout_layouts

SUITE_NAMES = [f"generated-{seed}" for seed in range(1_000_000, 1_000_008)] + ["small", "crossdock"]
SUITE_SHA256 = "cc7c97e3e62e7df17bf7a66ae88ac072ba4c018b0b2599698a82a3f1d052013c"
TINY_FCN = ["model=fcn", "model.channels=[8,8]", "model.kernels=[3,3]", "model.strides=[1,1]",
            "model.dilations=[1,2]", "model.hidden=8"]


def train_smoke(run, *overrides):
    subprocess.run([sys.executable, "-m", "wh_rl.train", "experiment=smoke", "train.progress=false",
                    "train.replications=50", "eval.at_end=false", "env.max_steps=30", f"hydra.run.dir={run}",
                    *overrides], check=True, capture_output=True)
    return run


@pytest.fixture(scope="module")
def fcn_run(tmp_path_factory):
    return train_smoke(tmp_path_factory.mktemp("fcn"), *TINY_FCN)


@pytest.fixture(scope="module")
def cnn_run(tmp_path_factory):
    return train_smoke(tmp_path_factory.mktemp("cnn"))


def test_heldout_suite_is_fixed_and_valid():
    layouts = heldout_layouts()
    assert [each.name for each in layouts] == SUITE_NAMES
    assert [(each.height, each.width) for each in layouts[-2:]] == [(10, 10), (20, 34)]
    assert all(16 <= each.height <= 32 and 16 <= each.width <= 32 for each in layouts[:-2])
    assert [each.rows for each in heldout_layouts()] == [each.rows for each in layouts]  # same maps every call
    for each in layouts:
        each.check_task_count(4)
    # the suite is fixed: a change to the generator or the hand-made maps that alters it must be deliberate
    # (every published held-out figure was scored on these maps)
    maps = "\n\n".join("\n".join(each.rows) for each in layouts)
    assert hashlib.sha256(maps.encode()).hexdigest() == SUITE_SHA256


def test_training_refuses_heldout_seeds(tmp_path, run_main):
    def cfg(seed, count):
        return Config(layout=LayoutConfig(name="generated", generator=GeneratorConfig(seed=seed, count=count)))

    cfg(HELDOUT_SEEDS.start - 5, 5)  # seeds up to 999,999: fine
    cfg(RESERVED_SEEDS.stop, 3)  # after the long-rack suite's seeds: fine
    with pytest.raises(ConfigError, match=r"seeds 1000010..1000010 overlap"):  # the 63x161 warehouse's
        cfg(LARGE_SEEDS[-1], 1)
    with pytest.raises(ConfigError, match=r"seeds 1000015..1000015 overlap"):  # the 128x128 serpentine's
        cfg(LONG_SEEDS[-1], 1)
    with pytest.raises(ConfigError, match=r"layout.generator.seed=999995: seeds 999995..1000004 overlap the "
                                          r"held-out suites' seeds 1000000..1000015"):
        cfg(HELDOUT_SEEDS.start - 5, 10)
    out = run_main(train_main, "wh_rl.train", "layout=generated", "layout.generator.seed=1000003",
                   f"hydra.run.dir={tmp_path / 'never'}", cwd=tmp_path)
    assert out.returncode == 1 and "overlap the held-out suite" in out.stderr and "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_env_frame_pads_every_map_and_refuses_a_smaller_one():
    cfg = Config(task_count=2, layout=LayoutConfig(name="small"), env=EnvConfig(num_envs=4, frame=[16, 20]))
    env = make_env(cfg)
    assert env.reset()["observation"].shape == (4, 4, 16, 20)
    assert env.base_env.layout.rows[0] == "#" * 20 and env.base_env.layout.rows[-1] == "#" * 20
    assert list(env.base_env.layout.rows[:10]) == [row + "#" * 10 for row in load_layout("small").rows]
    assert input_frame(cfg) == (16, 20)
    assert input_frame(Config(layout=LayoutConfig(name="paper"))) == (26, 26)
    with pytest.raises(LayoutError, match=r"small.yaml: a 10x10 map does not fit the 8x12 frame"):
        make_env(Config(task_count=2, layout=LayoutConfig(name="small"), env=EnvConfig(frame=[8, 12])))
    with pytest.raises(ConfigError, match=r"env.frame=\[16\]: must be \[height, width\]"):
        EnvConfig(frame=[16])


def test_trained_smoke_model_evaluates_on_the_heldout_suite(fcn_run, tmp_path, run_main):
    out = run_main(evaluate_main, "wh_rl.evaluate", f"checkpoint={fcn_run}", "suite=heldout", "replications=100",
                   "num_envs=10", "block_size=10", f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stderr
    saved = json.loads((tmp_path / "suite.json").read_text())
    assert (saved["suite"], saved["task_count"]) == ("heldout", 2)
    assert list(saved["maps"]) == SUITE_NAMES
    for reports in saved["maps"].values():
        assert (reports["dqn"]["replications"], reports["dqn"]["blocks"]) == (10, 1)
        assert reports["shortest_path"]["0"] == {"mean": 100.0, "std": 0.0}  # the exact rule, on every map
    pooled = saved["pooled"]
    assert (pooled["dqn"]["replications"], pooled["dqn"]["blocks"]) == (100, 10)
    for key in ("dqn", "rectilinear", "random"):  # one block a map: pooled = mean over maps
        per_map = [reports[key]["0"]["mean"] for reports in saved["maps"].values()]
        assert pooled[key]["0"]["mean"] == pytest.approx(sum(per_map) / len(per_map))
    assert "wh_rl.evaluate: crossdock (10/10): " in out.stderr
    table = (tmp_path / "table1.md").read_text()
    assert "| crossdock |" in table and "89.76" not in table  # the paper's figures belong to its layout only


def test_trained_paper_cnn_evaluates_on_an_unseen_map_that_fits_its_input(cnn_run):
    unseen = LayoutConfig(name="generated", generator=GeneratorConfig(seed=HELDOUT_SEEDS.start, height=[10, 10],
                                                                      width=[8, 10]))
    run = EvaluateConfig(checkpoint=str(cnn_run), replications=100, num_envs=50, device="cpu", layout=unseen)
    task_count, reports = evaluate_checkpoint(run)
    assert task_count == 2 and reports["dqn"]["replications"] == 100
    assert reports["shortest_path"]["0"]["mean"] == 100.0
    assert generate_layout(unseen.generator).rows != load_layout("small").rows
    with pytest.raises(LayoutError, match=r"crossdock.yaml: a 20x34 map does not fit the 10x10 frame"):
        evaluate_checkpoint(EvaluateConfig(checkpoint=str(cnn_run), replications=100, device="cpu",
                                           layout=LayoutConfig(name="crossdock")))


def test_suite_argument_errors(cnn_run):
    with pytest.raises(ConfigError, match=r"suite='all': the suites are: heldout"):
        EvaluateConfig(checkpoint="x", suite="all")
    with pytest.raises(ConfigError, match=r"give a suite or a layout, not both"):
        EvaluateConfig(checkpoint="x", suite="heldout", layout=LayoutConfig(name="small"))
    with pytest.raises(ConfigError, match=r"trace.replications=10: traces record one layout"):
        EvaluateConfig(checkpoint="x", suite="heldout", trace=EvaluateTraceConfig(replications=10))
    with pytest.raises(ConfigError, match=r"replications=500: suite=heldout has 10 maps; give a multiple of 1000"):
        evaluate_suite(EvaluateConfig(checkpoint=str(cnn_run), suite="heldout", replications=500, device="cpu"))


def test_evaluate_on_a_users_map_file(cnn_run, tmp_path, run_main):
    site = tmp_path / "site.txt"
    site.write_text("#######\n#.....#\n#.SSS.#\n#.....#\n#######\n")
    out = run_main(evaluate_main, "wh_rl.evaluate", f"checkpoint={cnn_run}", "layout=file", f"layout.path={site}",
                   "replications=100", f"hydra.run.dir={tmp_path / 'a'}")
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "a" / "baselines.json").read_text())["shortest_path"]["2"]["0"]["mean"] == 100.0
    out = run_main(evaluate_main, "wh_rl.evaluate", f"checkpoint={cnn_run}", "layout=file", f"hydra.run.dir={tmp_path / 'b'}")
    assert out.returncode == 1 and out.stderr.strip() == "wh_rl.evaluate: error: layout=file: give the map file as layout.path=<file>"
