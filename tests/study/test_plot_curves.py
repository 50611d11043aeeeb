"""tools/plot_curves.py (wh_rl.study.curves) on a short smoke run's CSV logs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("matplotlib", reason="the plot extra (pip install -e .[plot]) is not installed")

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import plot_curves  # noqa: E402


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    subprocess.run([sys.executable, "-m", "wh_rl.train", "-m", "experiment=smoke", "train.progress=false",
                    "train.replications=100", "eval.interval_replications=50", "env.max_steps=50", "task_count=2,3",
                    f"hydra.sweep.dir={runs}"], check=True, capture_output=True)
    return [runs / "0", runs / "1"]


def test_one_png_per_task_count(smoke_runs, tmp_path, capsys):
    assert plot_curves.main([*map(str, smoke_runs), "--out", str(tmp_path / "figures")]) == 0
    written = sorted(p.name for p in (tmp_path / "figures").iterdir())
    assert written == ["curves_2tasks.png", "curves_3tasks.png"]
    for name in written:
        data = (tmp_path / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert capsys.readouterr().out.split() == [str(tmp_path / "figures" / name) for name in written]


def test_two_seeds_of_one_task_count_get_their_own_files(smoke_runs, tmp_path):
    names = plot_curves.output_names([smoke_runs[0], smoke_runs[0]])
    assert names == ["curves_2tasks_seed0.png"] * 2  # the same run twice: refused by main
    assert plot_curves.main([str(smoke_runs[0]), str(smoke_runs[0]), "--out", str(tmp_path)]) == 2


def test_errors_name_the_path(tmp_path, capsys):
    assert plot_curves.main([str(tmp_path / "nowhere")]) == 2
    assert f"{tmp_path / 'nowhere'}: not a wh_rl.train run directory" in capsys.readouterr().err
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("task_count: 2\nseed: 0\n")
    (run / "logs" / "scalars" / "train").mkdir(parents=True)
    (run / "logs" / "scalars" / "train" / "within_0ft.csv").write_text("100,50.0\nbroken\n")
    assert plot_curves.main([str(run), "--out", str(tmp_path)]) == 2
    assert "within_0ft.csv: line 2 is not 'step,value': 'broken'" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.png*"))  # nothing half-written


@pytest.mark.parametrize("config, csv, why", [
    (b"task_count: [2\n", b"100,50.0\n", ".hydra/config.yaml: not a readable YAML config (ParserError)"),
    (b"layout: {name: small}\n", b"100,50.0\n", ".hydra/config.yaml: no 'task_count' or 'seed' key: not a wh_rl.train config"),
    (b"task_count: 2\nseed: 0\n", b"100,\xff\xfe\n", "logs/scalars/train/within_0ft.csv: not a text CSV file (invalid start byte at byte 4)"),
])
def test_unreadable_run_files_are_one_message_and_write_nothing(tmp_path, capsys, config, csv, why):
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_bytes(config)
    (run / "logs" / "scalars" / "train").mkdir(parents=True)
    (run / "logs" / "scalars" / "train" / "within_0ft.csv").write_bytes(csv)
    assert plot_curves.main([str(run), "--out", str(tmp_path / "figures")]) == 2
    assert capsys.readouterr().err == f"plot_curves: error: {run / why}\n"
    assert not (tmp_path / "figures").exists() or not any((tmp_path / "figures").iterdir())
