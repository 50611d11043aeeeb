"""tools/ablate_general.py and tools/table1_planner.py on the exact hand-set planner (fast, known: 100%)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from wh_rl.learner.checkpoint import load_checkpoint, save_checkpoint

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import ablate_general  # noqa: E402
import table1_planner  # noqa: E402


def trained_row(runs: Path, row: str, model: Path) -> None:
    """A finished row as the trainer leaves it: the exact planner as its checkpoint, and a summary."""
    saved = load_checkpoint(model)
    progress = {"frames": 40_000, "replications": 900, "updates": 1_750, "wall_seconds": 300.0}
    save_checkpoint(runs / row / "checkpoint.pt", {**saved, "progress": progress})
    (runs / row / "train_summary.json").write_text(json.dumps({"last_eval": {"0": {"mean": 97.0, "std": 0.0}}}))


def test_the_ablation_report_scores_each_trained_row(tmp_path, run_main, exact_planner_model):
    for row in ("dqn", "augment"):
        trained_row(tmp_path / "runs", row, exact_planner_model)
    run_main(ablate_general.main, "ablate_general.py", "--rows", "dqn", "augment", "--report-only",
             "--large-replications", "100", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path), check=True)
    rows = json.loads((tmp_path / "ablation_general.json").read_text())
    assert list(rows) == ["dqn", "augment"]
    assert rows["augment"]["overrides"] == ["buffer.augment=true"]
    for row in rows.values():
        assert (row["heldout_mean"], row["heldout_lowest"], row["heldout_no_selection"]) == (100.0, 100.0, 0.0)
        assert row["warehouse"] == {"mean": 100.0, "std": 0.0}
        assert (row["frames"], row["updates"], row["minutes"], row["training_eval"]) == (40_000, 1_750, 5.0, 97.0)
        assert 50 < row["rectilinear_heldout_mean"] < 100
    markdown = (tmp_path / "ablation_general.md").read_text()
    assert "| `augment` | each replay batch turned by one of the 8 symmetries (buffer.augment) | 100.00% |" in markdown


def test_the_ablation_refuses_an_untrained_row_and_bad_counts(tmp_path, run_main):
    missing = run_main(ablate_general.main, "ablate_general.py", "--rows", "k20", "--report-only",
                       "--runs", str(tmp_path), "--out", str(tmp_path))
    assert missing.returncode == 1 and "k20/train_summary.json" in missing.stderr and "train the row first" in missing.stderr
    assert "multiple of 1,000" in run_main(ablate_general.main, "ablate_general.py", "--replications", "500").stderr


def test_table1_rows_of_the_exact_planner(tmp_path, run_main, exact_planner_model):
    run_main(table1_planner.main, "table1_planner.py", "--models", f"exact={exact_planner_model}", "--replications",
             "100", "--out", str(tmp_path), check=True)
    results = json.loads((tmp_path / "table1_planner.json").read_text())
    assert list(results) == ["exact", "paper network (ours, table1.md)", "Li et al. (2018)", "rectilinear"]
    assert all(results["exact"][k]["0"] == {"mean": 100.0, "std": 0.0} for k in ("2", "3", "4"))
    assert results["Li et al. (2018)"]["4"]["0"] == {"mean": 82.82, "std": 2.16}
    assert results["paper network (ours, table1.md)"]["4"]["0"] == {"mean": 85.8333, "std": 4.0373}
    markdown = (tmp_path / "table1_planner.md").read_text()
    assert "| 4 tasks | exact | paper network (ours, table1.md) | Li et al. (2018) | rectilinear |" in markdown
    bad = run_main(table1_planner.main, "table1_planner.py", "--models", "nopath")
    assert bad.returncode == 2 and "nopath: give NAME=PATH" in bad.stderr
