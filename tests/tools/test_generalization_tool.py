"""tools/generalization.py end to end, with the exact hand-set planner (fast and known: 100%)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "generalization.py"
sys.path.insert(0, str(ROOT / "tools"))
import generalization  # noqa: E402

from wh_rl.warehouse import suite  # noqa: E402

MAPS = [f"generated-{seed}" for seed in range(1_000_000, 1_000_008)] + ["small", "crossdock", "paper",
                                                                         "generated-48x48", "generated-64x64",
                                                                         "warehouse", "longrack", "long-64x64",
                                                                         "serpentine-64x64"]


def small_long_sites() -> list:
    """The long-rack sites of at most 64x64 cells (the larger ones take minutes: the report's run has them)."""
    return [layout for layout in suite.long_layouts() if layout.height * layout.width <= 64 * 64]


def test_the_report_has_one_shape_and_the_exact_planner_is_exact(tmp_path, run_main, exact_planner_model, monkeypatch):
    monkeypatch.setattr(generalization, "long_layouts", small_long_sites)
    run_main(generalization.main, TOOL, "--model", str(exact_planner_model), "--tasks", "2", "--replications", "100",
             "--out", str(tmp_path), check=True)
    results = json.loads((tmp_path / "generalization.json").read_text())
    assert list(results) == ["general", "paper_cnn on paper", "shortest_path", "rectilinear", "random"]
    assert list(results["general"]) == MAPS
    assert list(results["paper_cnn on paper"]) == ["paper"]
    for name in MAPS:
        report = results["general"][name]["2"]
        assert report["0"] == {"mean": 100.0, "std": 0.0} and report["no_selection"] == 0.0, name
        assert report["replications"] == 100 and report["blocks"] == 1
        # the exact planner walks a shortest path: as many steps as the rule's exact distance
        assert report["mean_steps"] == results["shortest_path"][name]["2"]["mean_steps"]
    assert results["rectilinear"]["generated-1000003"]["2"]["0"]["mean"] < 100
    markdown = (tmp_path / "generalization.md").read_text()
    assert "| warehouse | 63x161 | 100.00 (0.00) |" in markdown
    assert "## Paper layout (zero-shot)" in markdown and "--tasks 2 --replications 100" in markdown
    assert "## Long-rack sites" in markdown and "| serpentine-64x64 | 64x64 | 100.00 (0.00) |" in markdown


def test_errors_are_one_line(tmp_path, run_main):
    assert "give whole blocks of 100" in run_main(generalization.main, TOOL, "--replications", "150").stderr
    missing = run_main(generalization.main, TOOL, "--model", str(tmp_path / "none.pt"), "--tasks", "2",
                       "--replications", "100", "--out", str(tmp_path))
    assert missing.returncode == 2 and "generalization: error:" in missing.stderr and "none.pt" in missing.stderr
    assert not (tmp_path / "generalization.json").exists()
