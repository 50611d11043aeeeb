"""tools/proxy_agreement.py: lever effects, ranks and agreement of a screening ablation with the full one."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import proxy_agreement  # noqa: E402
from proxy_agreement import RECIPE, average_ranks, pairs_alike, spearman  # noqa: E402


def ablation(path: Path, recipe: float, levers: dict[str, float], same: tuple[str, ...] = ()) -> Path:
    """An ablation.json as tools/ablate_recipe.py writes it (only the fields read here)."""
    rows = {RECIPE: {"override": "", "0": {"mean": recipe, "std": 1.0}}}
    for lever, mean in levers.items():
        rows[lever] = {"override": f"{lever}=off", "0": {"mean": mean, "std": 1.0},
                       **({"same_run_as_the_recipe": True} if lever in same else {})}
    path.write_text(json.dumps({**rows, "levers_missing": ["unscored"]}))
    return path


def run(monkeypatch, *args) -> None:
    monkeypatch.setattr(sys, "argv", ["proxy_agreement.py", *map(str, args)])
    proxy_agreement.main()


def test_ranks_share_ties_and_rank_one_is_the_largest():
    assert average_ranks([3.0, 1.0, 3.0, 0.0]).tolist() == [1.5, 3.0, 1.5, 4.0]
    assert average_ranks([0.5, 2.0, 1.0]).tolist() == [3.0, 1.0, 2.0]


def test_spearman_and_pairs_on_orders_worked_by_hand():
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # ranks 4,3,2,1 against 3,4,2,1: d = (1, -1, 0, 0), rho = 1 - 6 * 2 / (4 * 15) = 0.8
    assert spearman([1, 2, 3, 4], [2, 1, 3, 4]) == pytest.approx(0.8)
    assert math.isnan(spearman([1, 1, 1], [1, 2, 3]))
    assert pairs_alike([1, 2, 3, 4], [2, 1, 3, 4]) == (5, 6)
    assert pairs_alike([1, 1, 3], [1, 2, 3]) == (2, 2)  # the pair tied in the proxy is left out


def test_table_of_effects_ranked_by_the_full_ablation(monkeypatch, capsys, tmp_path):
    proxy = ablation(tmp_path / "proxy.json", 90.0, {"a": 80.0, "b": 88.0, "c": 60.0, "bf16": 90.0, "only_proxy": 1.0},
                     same=("bf16",))
    full = ablation(tmp_path / "full.json", 85.0, {"a": 84.0, "b": 75.0, "c": 45.0, "bf16": 85.0}, same=("bf16",))
    run(monkeypatch, proxy, full)
    out, err = capsys.readouterr()
    assert out.splitlines() == [
        "| lever off | proxy: points lost within 0 ft | proxy rank | full: points lost | full rank |",
        "|---|---:|---:|---:|---:|",
        "| c | +30.00 | 1 | +40.00 | 1 |",
        "| b | +2.00 | 3 | +10.00 | 2 |",
        "| a | +10.00 | 2 | +1.00 | 3 |",
        "",
        "Spearman's rank correlation over 3 levers: 0.50; pairs ordered alike: 2 of 3",
    ]
    assert err.splitlines() == [
        "proxy_agreement: bf16 is the recipe's own run in one file (no change on that host): left out",
        f"proxy_agreement: only_proxy is scored in {proxy} only: left out",
    ]


@pytest.mark.parametrize("content, message", [
    (None, "{path}: No such file or directory"),
    ("{not json", "{path}: not readable JSON (JSONDecodeError: "),
    (json.dumps({"a": {"0": {"mean": 1.0}}}), "{path} has no 'none (the recipe)' row: not an ablation.json"),
    (json.dumps({RECIPE: {"0": {"mean": 1.0}}, "a": {"override": "x"}}), "{path}: a row lacks its within-0-ft mean"),
])
def test_unreadable_inputs_are_one_message_naming_the_file(monkeypatch, tmp_path, content, message):
    path = tmp_path / "proxy.json"
    if content is not None:
        path.write_text(content)
    full = ablation(tmp_path / "full.json", 85.0, {"a": 80.0, "b": 70.0})
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, path, full)
    assert str(stop.value.code).startswith("proxy_agreement: " + message.format(path=path))


def test_fewer_than_two_common_levers_cannot_be_ranked(monkeypatch, tmp_path):
    proxy = ablation(tmp_path / "proxy.json", 90.0, {"a": 80.0})
    full = ablation(tmp_path / "full.json", 85.0, {"a": 80.0, "b": 70.0})
    with pytest.raises(SystemExit, match=r"^proxy_agreement: 1 lever\(s\) scored in both files; a ranking needs two$"):
        run(monkeypatch, proxy, full)
