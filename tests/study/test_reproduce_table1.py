"""tools/reproduce_table1.py and the protocol it runs (``wh_rl.study.table1``, ``wh_rl.study.records``,
``wh_rl.study.table1_report``)
end to end at toy scale, and the shipped models against their committed JSON."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from wh_rl.common.build_info import code_commit, cpu_name
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.learner.evaluation import format_stat
from wh_rl.learner.models import resolve_precision
from wh_rl.study.records import Run, RunTiming, budget_text, write_record
from wh_rl.study.table1 import budget_flags, budget_overrides, resolve_budget, train_command
from wh_rl.study.table1_report import mixed_protocols, training_cpus

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "reproduce_table1.py"
sys.path.insert(0, str(ROOT / "tools"))
import ablate_recipe  # noqa: E402
import compare_runs  # noqa: E402
import reproduce_table1  # noqa: E402

TOY = ["layout=small", "train.replications=120", "eval.interval_replications=50"]


def reproduction_args(tmp_path: Path) -> list[str]:
    return ["--tasks", "2", "--seeds", "0", "1", "--paper-preset", "--replications", "200", "--check-replications", "100",
            "--runs", str(tmp_path / "runs"), "--models", str(tmp_path / "models"), "--out", str(tmp_path / "out")]


@pytest.fixture(scope="module")
def toy_reproduction(tmp_path_factory) -> Path:
    """Two seeds and the literal preset of a toy Table 1 (2 tasks, the small map), two runs at a time."""
    tmp_path = tmp_path_factory.mktemp("toy_table1")
    subprocess.run([sys.executable, str(TOOL), *reproduction_args(tmp_path), "--minutes", "5", "--jobs", "2", *TOY],
                   check=True, capture_output=True, text=True)
    return tmp_path


def test_toy_reproduction_writes_the_report(toy_reproduction, run_main):
    tmp_path = toy_reproduction
    common = reproduction_args(tmp_path)
    runs = tmp_path / "runs"
    table = json.loads((tmp_path / "out" / "table1.json").read_text())
    assert list(table) == ["2", "paper_preset", "revisit_fallback"] and sorted(table["2"]["seeds"]) == ["0", "1"]
    seeds = [json.loads((runs / "2tasks" / f"seed{s}" / "evaluate" / "eval.json").read_text())["2"] for s in (0, 1)]
    for seed, evaluation in zip(("0", "1"), seeds):
        entry = dict(table["2"]["seeds"][seed])
        assert entry.pop("minutes_to_paper") is None  # a toy run never reaches the paper's figure
        assert entry.pop("threads") == 1  # --jobs 2: one thread each
        assert entry.pop("precision") == resolve_precision("auto", torch.device("cpu"))  # the recipe's auto, as resolved here
        assert entry.pop("commit") == code_commit()  # the code that trained it (this checkout)
        assert entry == evaluation
    # the mean over seeds of the block means; the std over all 4 blocks (2 a seed)
    assert table["2"]["0"]["mean"] == pytest.approx((seeds[0]["0"]["mean"] + seeds[1]["0"]["mean"]) / 2, abs=1e-4)
    assert (table["2"]["replications"], table["2"]["blocks"]) == (400, 4)
    preset = json.loads((runs / "paper_preset" / "2tasks" / "evaluate" / "eval.json").read_text())["2"]
    assert {k: v for k, v in table["paper_preset"]["2"].items() if k != "minutes_to_paper"} == preset
    assert load_checkpoint(runs / "paper_preset" / "2tasks" / "model.pt")["config"]["experiment"] == "paper"
    best = max((0, 1), key=lambda s: (seeds[s]["0"]["mean"], -s))
    fallback = json.loads((runs / "2tasks" / f"seed{best}" / "evaluate_fallback" / "eval.json").read_text())["2"]
    assert fallback["revisit_fallback"] is True and fallback["replications"] == 200
    assert table["revisit_fallback"]["2"] == {**fallback, "seed": best, "greedy_0ft": seeds[best]["0"]["mean"]}
    assert fallback["0"]["mean"] >= seeds[best]["0"]["mean"] and fallback["no_selection"] <= seeds[best]["no_selection"]
    shipped = tmp_path / "models" / "paper-2tasks.pt"
    assert shipped.read_bytes() == (runs / "2tasks" / f"seed{best}" / "model.pt").read_bytes()
    check = json.loads((tmp_path / "out" / "table1_check.json").read_text())
    assert (check["replications"], check["seed"], list(check["eval"])) == (100, 0, ["2"])
    assert sorted(check["baselines"]) == ["random", "rectilinear", "shortest_path"]
    assert check["baselines"]["shortest_path"]["2"]["0"] == {"mean": 100.0, "std": 0.0}
    markdown = (tmp_path / "out" / "table1.md").read_text()
    assert "| 0 ft | " in markdown and "89.76 (1.44)" in markdown and "| 2 | " in markdown
    assert "experiment=paper" in markdown and "| table1 2 tasks seed 1 | 1 | " in markdown  # --jobs 2: one thread each
    assert f"| table1 2 tasks seed 1 | 1 | {table['2']['seeds']['1']['precision']} | {code_commit()} | " in markdown
    assert f"- CPU the runs trained on: {cpu_name()}.\n" in markdown  # all three runs on this machine
    assert f"| 2 | {best} | {seeds[best]['0']['mean']:.2f} | {fallback['0']['mean']:.2f} (" in markdown
    assert (f"--tasks 2 --seeds 0 1 --minutes 5 --jobs 2 --paper-preset 2 --runs {runs} --models {tmp_path / 'models'} "
            f"--out {tmp_path / 'out'} layout=small train.replications=120 eval.interval_replications=50") in markdown
    assert (tmp_path / "out" / "curves_2tasks.png").read_bytes()[:4] == b"\x89PNG"
    before = (tmp_path / "out" / "table1.json").read_text()
    run_main(reproduce_table1.main, TOOL, *common, "--jobs", "2", "--report-only", check=True)
    assert (tmp_path / "out" / "table1.json").read_text() == before


def test_no_train_reports_the_finished_seeds_and_names_the_missing_one(toy_reproduction, run_main):
    tmp_path = toy_reproduction
    args = [a if a != str(tmp_path / "out") else str(tmp_path / "partial") for a in reproduction_args(tmp_path)]
    seeds = args.index("--seeds") + 1
    args[seeds:seeds + 2] = ["2", "0", "1"]  # seed 2, named first, was never trained
    run_main(reproduce_table1.main, TOOL, *args, "--no-train", "--no-ship", *TOY, check=True)
    assert not (tmp_path / "runs" / "2tasks" / "seed2").exists()
    table = json.loads((tmp_path / "partial" / "table1.json").read_text())
    full = json.loads((tmp_path / "out" / "table1.json").read_text())
    assert sorted(table["2"]["seeds"]) == ["0", "1"] and table["2"]["seeds_missing"] == [2]
    assert {k: v for k, v in table["2"].items() if k != "seeds_missing"} == full["2"]
    assert "seeds_missing" not in full["2"]
    markdown = (tmp_path / "partial" / "table1.md").read_text()
    assert "**Not trained or not evaluated, so not in the figures above:** 2 tasks: seed 2 (of seeds 2 0 1)." in markdown
    best = max((0, 1), key=lambda s: (table["2"]["seeds"][str(s)]["0"]["mean"], -s))
    assert table["2"]["best_seed"] == full["2"]["best_seed"] == best
    assert ("# or, per run, from its exported model (--no-ship: nothing was shipped):\n"
            f"python -m wh_rl.evaluate checkpoint={tmp_path / 'runs'}/2tasks/seed{best}/model.pt replications=") in markdown
    assert "the shipped" not in markdown


def test_keep_shipped_leaves_the_model_and_carries_its_check(toy_reproduction, tmp_path, run_main):
    args = reproduction_args(toy_reproduction)
    out, models = tmp_path / "out", tmp_path / "models"
    args[args.index("--out") + 1], args[args.index("--models") + 1] = str(out), str(models)
    models.mkdir()
    (models / "paper-2tasks.pt").write_bytes(b"the better model")
    out.mkdir()
    committed = json.loads((toy_reproduction / "out" / "table1_check.json").read_text())
    committed["eval"]["2"]["0"]["mean"] = 99.0  # a different model's check: carried as it is
    (out / "table1_check.json").write_text(json.dumps(committed))
    run_main(reproduce_table1.main, TOOL, *args, *TOY, "--no-train", "--keep-shipped", "2", check=True)
    assert (models / "paper-2tasks.pt").read_bytes() == b"the better model"
    assert json.loads((out / "table1_check.json").read_text()) == committed
    assert "the best seed, except 2 tasks, kept from before" in (out / "table1.md").read_text()
    del committed["eval"]["2"]
    (out / "table1_check.json").write_text(json.dumps(committed))
    failed = run_main(reproduce_table1.main, TOOL, *args, "--report-only", "--keep-shipped", "2")
    assert failed.returncode == 1 and f"--keep-shipped 2: {out / 'table1_check.json'} has no check for 2 tasks" in failed.stderr


def test_the_records_outlive_the_runs(toy_reproduction, tmp_path, run_main):
    """A new checkout has the committed records and no run directories: the report is remade from
    the records alone, nothing retrains, and the best seed ships from the model its record keeps."""
    records = toy_reproduction / "out" / "runs"
    best = json.loads((toy_reproduction / "out" / "table1.json").read_text())["2"]["best_seed"]
    for seed in (0, 1):
        record = records / "2tasks" / f"seed{seed}"
        run_dir = toy_reproduction / "runs" / "2tasks" / f"seed{seed}"
        kept = sorted(str(p.relative_to(record)) for p in record.rglob("*") if p.is_file())
        curves = sorted(f"logs/scalars/{kind}/{p.name}" for kind in ("eval", "train")
                        for p in (run_dir / "logs" / "scalars" / kind).glob("*.csv") if p.name not in ("loss.csv", "lr.csv"))
        evaluations = sorted(str(p.relative_to(run_dir)) for p in run_dir.glob("evaluate*/*.json"))
        model = ["model.pt"] if seed == best else []  # the best seed's record keeps its model, no other does
        assert kept == sorted(["config.yaml", "train_summary.json", *curves, *evaluations, *model])
        assert "evaluate/eval.json" in evaluations and "logs/scalars/train/within_0ft.csv" in curves
        assert (record / "evaluate" / "eval.json").read_bytes() == (run_dir / "evaluate" / "eval.json").read_bytes()
        assert OmegaConf.to_container(OmegaConf.load(record / "config.yaml")) == load_checkpoint(run_dir / "model.pt")["config"]
    best_model = (toy_reproduction / "runs" / "2tasks" / f"seed{best}" / "model.pt").read_bytes()
    assert (records / "2tasks" / f"seed{best}" / "model.pt").read_bytes() == best_model
    assert not list(records.glob("*/*.partial")) and not list(records.glob("*/*.old"))

    out = tmp_path / "out"
    shutil.copytree(records, out / "runs")
    args = reproduction_args(tmp_path)  # --runs names a directory that does not exist
    run_main(reproduce_table1.main, TOOL, *args, "--report-only", check=True)
    assert (out / "table1.json").read_text() == (toy_reproduction / "out" / "table1.json").read_text()
    elsewhere = tmp_path / "elsewhere"  # --records: the records apart from the report
    run_main(reproduce_table1.main, TOOL, *args, "--out", elsewhere, "--records", out / "runs", "--report-only", check=True)
    assert (elsewhere / "table1.json").read_text() == (out / "table1.json").read_text()
    # the command names every path that is not the default, or it would remake the project's own report
    assert (f"--paper-preset 2 --runs {tmp_path / 'runs'} --models {tmp_path / 'models'} --out {elsewhere} "
            f"--records {out / 'runs'}\n") in (elsewhere / "table1.md").read_text()
    (out / "table1.json").unlink()
    run_main(reproduce_table1.main, TOOL, *args, "--no-train", "--no-ship", *TOY, check=True)
    assert not (tmp_path / "runs").exists()  # recorded runs count as finished and scored: nothing trains
    assert (out / "table1.json").read_text() == (toy_reproduction / "out" / "table1.json").read_text()
    run_main(reproduce_table1.main, TOOL, *args, "--no-train", *TOY, check=True)
    assert (tmp_path / "models" / "paper-2tasks.pt").read_bytes() == best_model  # shipped from the record
    shipped_record = out / "runs" / "2tasks" / f"seed{best}"  # remade with the new check: nothing else lost
    assert sorted(str(p.relative_to(shipped_record)) for p in shipped_record.rglob("*")) == sorted(
        str(p.relative_to(records / "2tasks" / f"seed{best}")) for p in (records / "2tasks" / f"seed{best}").rglob("*"))

    (out / "runs" / "2tasks" / f"seed{best}" / "model.pt").unlink()
    (tmp_path / "models" / "paper-2tasks.pt").unlink()
    failed = run_main(reproduce_table1.main, TOOL, *args, "--no-train", *TOY)
    assert failed.returncode == 1 and failed.stderr.strip().splitlines() == [
        f"reproduce_table1: the best 2-task seed, {best}, has no model.pt in {tmp_path / 'runs' / '2tasks' / f'seed{best}'} "
        f"or its record {out / 'runs' / '2tasks' / f'seed{best}'}: shipping it needs it retrained",
        f"reproduce_table1: shipping paper-2tasks.pt needs {tmp_path / 'runs' / '2tasks' / f'seed{best}' / 'model.pt'}, "
        f"but only the record {out / 'runs' / '2tasks' / f'seed{best}'} of table1 2 tasks seed {best} is left (the run "
        "directory is gone, and the record keeps no model): retrain it, or leave its task count out (--no-ship, "
        "--keep-shipped K)"]
    assert not (tmp_path / "models" / "paper-2tasks.pt").exists()


def test_a_later_seed_finds_the_best_model_among_earlier_records(toy_reproduction, tmp_path, run_main):
    """Seeds recorded by earlier invocations count: when the seed recorded first holds the model and a
    later invocation records another, only the better of the two keeps it."""
    best = json.loads((toy_reproduction / "out" / "table1.json").read_text())["2"]["best_seed"]
    other = 1 - best
    records, runs = tmp_path / "records", tmp_path / "runs"
    shutil.copytree(toy_reproduction / "out" / "runs", records)
    shutil.copytree(toy_reproduction / "runs", runs)
    (records / "2tasks" / f"seed{best}" / "model.pt").replace(records / "2tasks" / f"seed{other}" / "model.pt")
    run_main(reproduce_table1.main, TOOL, "--tasks", "2", "--seeds", other, "--replications", "200", "--no-train",
             "--no-ship", "--runs", runs, "--records", records, "--out", tmp_path / "out", *TOY, check=True)
    assert not (records / "2tasks" / f"seed{other}" / "model.pt").exists()
    assert (records / "2tasks" / f"seed{best}" / "model.pt").read_bytes() == (
        runs / "2tasks" / f"seed{best}" / "model.pt").read_bytes()


def test_shipping_adds_its_check_to_the_record_and_keeps_the_records_training(toy_reproduction, tmp_path, run_main):
    """A run directory trained again after its record was made (the same model, other wall times):
    shipping from it adds the check evaluation to the record and leaves the record's timing alone."""
    best = json.loads((toy_reproduction / "out" / "table1.json").read_text())["2"]["best_seed"]
    runs, records = tmp_path / "runs", tmp_path / "records"
    shutil.copytree(toy_reproduction / "runs", runs)
    shutil.copytree(toy_reproduction / "out" / "runs", records)
    record = records / "2tasks" / f"seed{best}"
    training = {path: path.read_bytes() for path in [record / "train_summary.json", *record.glob("logs/scalars/*/*.csv")]}
    run_dir = runs / "2tasks" / f"seed{best}"
    summary = json.loads((run_dir / "train_summary.json").read_text())
    summary["progress"]["wall_seconds"] += 600.0
    (run_dir / "train_summary.json").write_text(json.dumps(summary))
    (run_dir / "logs" / "scalars" / "eval" / "wall_seconds.csv").write_text("1,1.0\n")
    shutil.rmtree(record / "evaluate_check")
    run_main(reproduce_table1.main, TOOL, "--tasks", "2", "--seeds", "0", "1", "--replications", "200",
             "--check-replications", "100", "--no-train", "--runs", runs, "--records", records,
             "--models", tmp_path / "models", "--out", tmp_path / "out", *TOY, check=True)
    assert (record / "evaluate_check" / "eval.json").read_bytes() == (run_dir / "evaluate_check" / "eval.json").read_bytes()
    assert {path: path.read_bytes() for path in training} == training


def test_relative_paths_mean_the_callers_directory_for_the_jobs_too(toy_reproduction, tmp_path, run_main):
    """The evaluations run from the repository root; paths given relative to elsewhere still reach them."""
    work = tmp_path / "work"
    shutil.copytree(toy_reproduction / "runs", work / "runs")
    shutil.rmtree(work / "runs" / "2tasks" / "seed0" / "evaluate")  # evaluated again, by a job
    run_main(reproduce_table1.main, TOOL, "--tasks", "2", "--seeds", "0", "--replications", "200", "--no-train",
             "--no-ship", "--runs", "runs", "--records", "records", "--out", "out", *TOY, cwd=work, check=True)
    assert (work / "runs" / "2tasks" / "seed0" / "evaluate" / "eval.json").is_file()
    assert json.loads((work / "out" / "table1.json").read_text())["2"]["seeds"]["0"]["0"]["mean"] == json.loads(
        (toy_reproduction / "out" / "table1.json").read_text())["2"]["seeds"]["0"]["0"]["mean"]


@pytest.mark.parametrize("killed_after", ["the old record moved aside", "the new record moved in"])
def test_a_record_killed_mid_copy_is_whole_at_the_next_copy(tmp_path, killed_after):
    """A copy killed between its two renames leaves ``<record>.old`` beside the record or instead of
    it; the next copy keeps the right one's files (the model) and leaves no ``.old`` behind."""
    run_dir, record = tmp_path / "runs" / "seed0", tmp_path / "records" / "seed0"
    (run_dir / "evaluate").mkdir(parents=True)
    (run_dir / "evaluate" / "eval.json").write_text('{"new": true}')
    old = record.with_name("seed0.old")
    old.mkdir(parents=True)
    (old / "model.pt").write_bytes(b"model")
    if killed_after == "the new record moved in":
        shutil.copytree(old, record)
        (record / "train_summary.json").write_text("{}")
        (old / "stale.json").write_text("{}")
    write_record(Run(2, 0, "table1", run_dir, record))
    kept = sorted(str(p.relative_to(record)) for p in record.rglob("*") if p.is_file())
    expected = ["evaluate/eval.json", "model.pt"] + (["train_summary.json"] if killed_after == "the new record moved in" else [])
    assert kept == expected and (record / "evaluate" / "eval.json").read_text() == '{"new": true}'
    assert sorted(p.name for p in record.parent.iterdir()) == ["seed0"]


def test_rejects_task_counts_the_paper_does_not_have(tmp_path):
    out = subprocess.run([sys.executable, str(TOOL), "--tasks", "5", "--out", str(tmp_path)], capture_output=True, text=True)
    assert out.returncode == 1 and "--tasks [5]: the paper's Table 1 has 2, 3 and 4 tasks only" in out.stderr


def test_toy_ablation_turns_one_lever_off_beside_the_recipe(toy_reproduction):
    tmp_path = toy_reproduction  # the recipe's own run (seed 0) is the reproduction's: only the ablated run trains
    before = (tmp_path / "runs" / "2tasks" / "seed0" / "checkpoint.pt").read_bytes()
    tool = ROOT / "tools" / "ablate_recipe.py"
    common = ["--levers", "mask_obstacles", "--tasks", "2", "--frames", "400", "--replications", "200",
              "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "ablation_out")]
    subprocess.run([sys.executable, str(tool), *common, *TOY], check=True, capture_output=True, text=True)
    assert (tmp_path / "runs" / "2tasks" / "seed0" / "checkpoint.pt").read_bytes() == before
    table = json.loads((tmp_path / "ablation_out" / "ablation.json").read_text())
    assert list(table) == ["none (the recipe)", "mask_obstacles"]
    assert table["mask_obstacles"]["override"] == "policy.mask_obstacles=false"
    # a toy run never reaches the paper's figure: neither its minutes nor its action steps
    assert (table["mask_obstacles"]["minutes_to_paper"], table["mask_obstacles"]["frames_to_paper"]) == (None, None)
    ablated = load_checkpoint(tmp_path / "runs" / "ablation" / "mask_obstacles" / "model.pt")
    recipe = load_checkpoint(tmp_path / "runs" / "2tasks" / "seed0" / "model.pt")["config"]
    assert (ablated["config"]["policy"]["mask_obstacles"], recipe["policy"]["mask_obstacles"]) == (False, True)
    # --frames: the budget in action steps (10 batches of 40) instead of the reproduction's minutes
    assert ablated["config"]["train"] == {**recipe["train"], "max_frames": 400, "max_minutes": None}
    assert ablated["progress"]["frames"] == 400
    assert ({k: v for k, v in ablated["config"].items() if k not in ("policy", "train")}
            == {k: v for k, v in recipe.items() if k not in ("policy", "train")})
    for lever, run_dir in (("mask_obstacles", tmp_path / "runs" / "ablation" / "mask_obstacles"),
                           ("none (the recipe)", tmp_path / "runs" / "2tasks" / "seed0")):
        scored = json.loads((run_dir / "evaluate" / "eval.json").read_text())["2"]
        assert {k: table[lever][k] for k in scored} == scored
    markdown = (tmp_path / "ablation_out" / "ablation.md").read_text()
    summary = json.loads((tmp_path / "runs" / "ablation" / "mask_obstacles" / "train_summary.json").read_text())
    assert table["mask_obstacles"]["threads"] == summary["threads"] and summary["commit"] == code_commit()
    assert f"| mask_obstacles | `policy.mask_obstacles=false` | {summary['threads']} | {code_commit()} | " in markdown
    assert "Paper: 89.76%" in markdown and f"- CPU the runs trained on: {cpu_name()}.\n" in markdown
    assert ("seed 0, 400 action steps each with `layout=small`, `train.replications=120`, "
            "`eval.interval_replications=50` in every run, ") in markdown
    assert (f"--tasks 2 --seed 0 --frames 400 --jobs 1 --replications 200 --runs {tmp_path / 'runs'} "
            f"--out {tmp_path / 'ablation_out'} layout=small") in markdown  # its paths, not the project's


@pytest.mark.parametrize("flags, same", [(frozenset({"avx2"}), ["bf16"]), (frozenset({"avx2", "amx_bf16"}), [])])
def test_a_lever_that_changes_nothing_on_this_host_is_the_recipes_own_run(monkeypatch, flags, same):
    """``model.precision=fp32`` turns bf16 off only where ``auto`` means bf16 (a CPU with native
    bfloat16): elsewhere the run would repeat the recipe's, step for step, so it is not trained."""
    import ablate_recipe
    monkeypatch.setattr("wh_rl.learner.models.cpu_flags", lambda: flags)
    levers = list(ablate_recipe.LEVERS)
    assert ablate_recipe.levers_off_already(levers, ["device=cpu"]) == same
    assert ablate_recipe.trained_config(["device=cpu"]).model.precision == ("bf16" if not same else "fp32")


def test_compare_runs_puts_each_run_beside_its_overrides_and_figures(toy_reproduction, run_main):
    runs = toy_reproduction / "runs"
    seed0, preset = runs / "2tasks" / "seed0", runs / "paper_preset" / "2tasks"
    proc = run_main(compare_runs.main, "compare_runs.py", seed0, preset, check=True)
    header, rule, *rows = proc.stdout.splitlines()
    assert header.startswith("| run | overrides | threads | updates |") and len(rows) == 2
    for directory, row in zip((seed0, preset), rows):
        cells = [c.strip() for c in row.strip("|").split("|")]
        summary = json.loads((directory / "train_summary.json").read_text())
        figures = json.loads((directory / "evaluate" / "eval.json").read_text())["2"]
        assert cells[0] == str(directory)
        assert cells[2] == str(summary["threads"])  # the toy runs two at a time, one thread each
        assert cells[3:5] == [f"{summary['progress']['updates']:,}", f"{summary['progress']['frames']:,}"]
        assert cells[5] == f"{figures['0']['mean']:.2f} ({figures['0']['std']:.2f})"
        assert cells[8] == "not reached"
    assert "`experiment=paper`" in rows[1] and "`seed=0`" in rows[0]


def test_compare_runs_reads_a_record_and_names_an_unreadable_file_before_printing(tmp_path, run_main):
    record = ROOT / "docs" / "results" / "runs" / "4tasks" / "seed1"  # a committed record: no .hydra, no checkpoint
    proc = run_main(compare_runs.main, "compare_runs.py", record, check=True)
    row = proc.stdout.splitlines()[2]
    figures = json.loads((record / "evaluate" / "eval.json").read_text())["4"]
    assert row.startswith(f"| {record} | (a record: not kept) | ") and f"| {format_stat(figures['0'])} |" in row
    eval_csv = "logs/scalars/eval/within_0ft.csv"
    for damaged, text, why in (
            ("train_summary.json", "{not json", "train_summary.json: not readable JSON (JSONDecodeError: "),
            ("train_summary.json", '{"threads": 2}', "train_summary.json: no 'progress' with 'updates' and 'frames': "
                                                     "not a wh_rl.train summary\n"),
            ("evaluate/eval.json", '{"2": {}}', "evaluate/eval.json: no 4-task figures\n"),
            (eval_csv, "step,value,extra\n", f"{eval_csv}: line 1 is not 'step,value': 'step,value,extra'\n"),
            (eval_csv, "", f"{eval_csv}: no greedy evaluation during training\n"),
            ("logs/scalars/eval/frames.csv", None, "logs/scalars/eval/frames.csv: No such file or directory\n"),
            (".hydra/overrides.yaml", "[seed=1", ".hydra/overrides.yaml: not readable YAML (ParserError)\n"),
            (".hydra/overrides.yaml", "seed: 1\n", ".hydra/overrides.yaml: not Hydra's list of overrides\n")):
        copy = tmp_path / f"{damaged.replace('/', '_')}_{len(text or '')}"
        shutil.copytree(record, copy)
        if text is None:
            (copy / damaged).unlink()
        else:
            (copy / damaged).parent.mkdir(exist_ok=True)  # a record has no .hydra/: the copy becomes a run directory
            (copy / damaged).write_text(text)
        proc = run_main(compare_runs.main, "compare_runs.py", record, copy)
        assert proc.returncode == 1 and proc.stdout == ""  # no half table before the message
        assert proc.stderr.startswith(f"compare_runs: {copy}/{why}") and proc.stderr.count("\n") == 1, proc.stderr


def test_compare_runs_curve_averages_each_runs_evaluations_per_stretch_of_action_steps(tmp_path, run_main):
    """``--curve``: a stretch takes the evaluations after its start up to and including its end; the
    stretches run to the longest run's last evaluation; a stretch a run made none in is ``-``."""
    record = ROOT / "docs" / "results" / "runs" / "4tasks" / "seed1"
    runs = []
    for name, frames, within in (("a", [50_000, 100_000, 150_000, 250_000], [10, 20, 30, 40]),
                                 ("b", [40_000, 260_000], [5, 6])):
        run = tmp_path / name
        shutil.copytree(record, run)
        scalars = run / "logs" / "scalars" / "eval"
        for file, values in (("frames", frames), ("within_0ft", within), ("wall_seconds", frames)):
            (scalars / f"{file}.csv").write_text("".join(f"{1000 * (i + 1)},{v}\n" for i, v in enumerate(values)))
        runs.append(run)
    proc = run_main(compare_runs.main, "compare_runs.py", *runs, "--curve", "100000", check=True)
    assert proc.stdout.splitlines()[-6:] == [
        "Training evaluations within 0 ft (%), mean per 100,000 action steps:", "",
        "| run | 0–100k | 100k–200k | 200k–300k |", "|---|---:|---:|---:|",
        f"| {runs[0]} | 15.0 | 30.0 | 40.0 |", f"| {runs[1]} | 5.0 | - | 6.0 |"]
    proc = run_main(compare_runs.main, "compare_runs.py", *runs, "--curve", "0")
    assert proc.returncode == 2 and proc.stderr.endswith("argument --curve: 0: must be at least 1\n")


@pytest.mark.parametrize("damaged, text, why", [
    ("evaluate/eval.json", "{not json", "evaluate/eval.json: not readable JSON (JSONDecodeError: "),
    ("evaluate/eval.json", '{"4": {"0": {"mean": 90.0, "std": 1.0}}}', "evaluate/eval.json: no 4-task figures\n"),
    ("train_summary.json", "[]", "train_summary.json: no 'progress' with 'updates' and 'frames': not a wh_rl.train summary\n"),
    ("logs/scalars/eval/within_0ft.csv", "", "logs/scalars/eval/within_0ft.csv: no greedy evaluation during training\n"),
    ("logs/scalars/eval/wall_seconds.csv", None, "logs/scalars/eval/wall_seconds.csv: No such file or directory\n"),
    ("config.yaml", "train: [", "config.yaml: not a readable YAML config (ParserError)\n"),
])
def test_a_damaged_record_is_one_message_naming_its_file_and_no_report(tmp_path, monkeypatch, damaged, text, why):
    """``--report-only`` over a committed record with one file damaged: one line naming that file
    (no traceback), and no report written, since every record is checked before anything is."""
    records, out = tmp_path / "records", tmp_path / "out"
    record = records / "4tasks" / "seed0"
    shutil.copytree(ROOT / "docs" / "results" / "amx_bf16" / "runs" / "4tasks" / "seed0", record,
                    ignore=shutil.ignore_patterns("model.pt"))
    argv = ["reproduce_table1.py", "--tasks", "4", "--seeds", "0", "--report-only", "--no-ship",
            "--records", str(records), "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    reproduce_table1.main()  # the undamaged record makes a report
    assert json.loads((out / "table1.json").read_text())["4"]["seeds"]["0"]["0"]["mean"] == 86.86
    shutil.rmtree(out)
    if text is None:
        (record / damaged).unlink()
    else:
        (record / damaged).write_text(text)
    with pytest.raises(SystemExit) as exit_:
        reproduce_table1.main()
    message = f"{exit_.value.code}\n"
    assert message.startswith(f"reproduce_table1: {record}/{why}") and message.count("\n") == 1, message
    assert not (out / "table1.json").exists() and not (out / "table1.md").exists() and not list(out.glob("*.png"))


def test_compare_runs_names_an_unfinished_run(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "compare_runs.py"), str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip() == f"compare_runs: {tmp_path}/train_summary.json not found: {tmp_path} is not a finished training run"


def test_the_report_names_each_cpu_with_its_runs_and_the_runs_trained_before_the_record():
    def timing(cpu):
        return RunTiming({}, None, {}, 2, "bf16", "abc1234", cpu, "1,300,000 action steps")

    runs = [Run(4, seed, "table1", Path(f"seed{seed}")) for seed in (0, 1, 2)]
    assert training_cpus({r: timing("Xeon") for r in runs}) == ["- CPU the runs trained on: Xeon."]
    mixed = dict(zip(runs, (timing("Xeon"), timing("EPYC"), timing(None))))
    assert training_cpus(mixed) == [
        "- CPUs the runs trained on: Xeon (table1 4 tasks seed 0); EPYC (table1 4 tasks seed 1); "
        "not recorded (table1 4 tasks seed 2)."]


def test_an_ablation_report_names_its_runs_by_lever_in_the_cpu_line():
    import ablate_recipe

    def run(*overrides):
        return Run(4, 0, "table1", Path("/".join(("r", *overrides))), overrides=tuple(overrides))

    recipe, n_steps, gamma = run(), run("loss.n_steps=1"), run("loss.gamma=0.99")
    runs = {ablate_recipe.RECIPE: recipe, "bf16": recipe, "n_steps": n_steps, "gamma_095": gamma}  # bf16: the recipe's run
    names = ablate_recipe.run_names(runs)
    assert names == {recipe: "the recipe", n_steps: "n_steps", gamma: "gamma_095"}
    timing = {r: RunTiming({}, None, {}, 1, "bf16", None, cpu, "-")
              for r, cpu in ((recipe, "Xeon"), (n_steps, None), (gamma, "Xeon"))}
    assert training_cpus(timing, names) == [
        "- CPUs the runs trained on: Xeon (the recipe, gamma_095); not recorded (n_steps)."]


def test_a_table_of_mixed_protocols_says_how_each_task_count_trained():
    args = argparse.Namespace(seeds=[0, 1, 2], frames=1_300_000, minutes=None, tasks=[2, 3, 4], paper_preset=[4])
    one = {("table1", 2): 1, ("table1", 3): 1, ("table1", 4): 1, ("paper", 4): 1}
    assert mixed_protocols(args, one) == []  # one protocol: the command says it
    assert mixed_protocols(args, {**one, ("table1", 2): 2, ("table1", 3): 2}) == [
        "- Trained under different protocols (the threads column): 2, 3 tasks with `--jobs 2`; 4 tasks and the "
        "`experiment=paper` row at 4 tasks with `--jobs 1`. To train them so: `--tasks 2 3 --seeds 0 1 2 --frames "
        "1300000 --jobs 2 --no-ship`, then `--tasks 4 --seeds 0 1 2 --frames 1300000 --jobs 1 --paper-preset 4 "
        "--no-ship`, then the command above with `--no-train`."]
    # this repository's table: the preset shared the cores with 3 tasks' seed 2, not 4 tasks' protocol
    assert mixed_protocols(args, {**one, ("table1", 3): 2, ("paper", 4): 2}) == [
        "- Trained under different protocols (the threads column): 2, 4 tasks with `--jobs 1`; 3 tasks and the "
        "`experiment=paper` row at 4 tasks with `--jobs 2`. To train them so: `--tasks 2 4 --seeds 0 1 2 --frames "
        "1300000 --jobs 1 --no-ship`, then `--tasks 3 --seeds 0 1 2 --frames 1300000 --jobs 2 --paper-preset 4 "
        "--no-ship`, then the command above with `--no-train`."]
    # only the preset differs: its step comes last, when the 4-task seeds it names are trained and kept
    assert mixed_protocols(args, {**one, ("paper", 4): 2})[0].endswith(
        "To train them so: `--tasks 2 3 4 --seeds 0 1 2 --frames 1300000 --jobs 1 --no-ship`, then `--tasks 4 --seeds "
        "0 1 2 --frames 1300000 --jobs 2 --paper-preset 4 --no-ship`, then the command above with `--no-train`.")
    note = mixed_protocols(args, {("table1", 2): None, ("table1", 3): 2, ("table1", 4): 2})[0]
    assert note.startswith("- Trained under different protocols (the threads column): 2 tasks with mixed or "
                           "unrecorded threads; 3, 4 tasks with `--jobs 2`. To train them so: `--tasks 3 4 ")


def budget_args(*overrides: str, frames=None, minutes=None) -> argparse.Namespace:
    return argparse.Namespace(frames=frames, minutes=minutes, overrides=list(overrides))


def test_the_budget_defaults_to_the_recipes_action_steps_for_every_run_the_literal_preset_included(tmp_path):
    args = budget_args()
    resolve_budget(args, "reproduce_table1")
    assert (args.frames, args.minutes) == (1_300_000, None)  # conf/experiment/table1.yaml's train.max_frames
    args.seeds, args.tasks, args.jobs = [0], [4], 1
    for experiment in ("table1", "paper"):
        command = train_command(args, Run(4, 0, experiment, tmp_path / experiment))
        assert command[command.index(f"experiment={experiment}") + 3:][:2] == ["train.max_frames=1300000", "train.max_minutes=null"]
    assert budget_flags(args) == "--frames 1300000"
    assert budget_text(args.frames, args.minutes) == "1,300,000 action steps"


def test_the_budget_follows_an_override_or_the_options():
    overridden = budget_args("train.max_frames=5000", "train.max_minutes=2")
    resolve_budget(overridden, "reproduce_table1")
    assert (overridden.frames, overridden.minutes) == (5000, 2.0)
    assert budget_text(5000, 2.0) == "5,000 action steps or 2 minutes, whichever ended first"
    minutes = budget_args(minutes=30.0)
    resolve_budget(minutes, "reproduce_table1")  # an option given: the recipe's frames do not apply
    assert (minutes.frames, minutes.minutes, budget_flags(minutes)) == (None, 30.0, "--minutes 30")
    assert budget_overrides(minutes) == ["train.max_frames=null", "train.max_minutes=30.0"]


@pytest.mark.parametrize("options, message", [
    (dict(frames=0), "reproduce_table1: --frames 0: must be at least 1"),
    (dict(minutes=-1.0), "reproduce_table1: --minutes -1: must be positive"),
])
def test_a_bad_budget_is_one_clear_error(options, message):
    with pytest.raises(SystemExit, match=f"^{message}$"):
        resolve_budget(budget_args(**options), "reproduce_table1")


@pytest.mark.parametrize("override, message", [
    ("trian.max_frames=5", "reproduce_table1: Could not override 'trian.max_frames'."),
    ("train.max_frames=0", "reproduce_table1: train.max_frames=0: must be at least 1 (or null)"),
])
def test_a_bad_override_is_one_clear_error_before_anything_trains(override, message):
    with pytest.raises(SystemExit) as stop:
        resolve_budget(budget_args(override), "reproduce_table1")
    assert str(stop.value).startswith(message)


def test_a_report_without_any_evaluated_run_names_the_records_it_read(tmp_path, run_main):
    out = run_main(reproduce_table1.main, TOOL, "--tasks", "3", "--seeds", "2", "--report-only", "--no-ship",
                   "--records", tmp_path / "records", "--out", tmp_path / "out")
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (f"reproduce_table1: no evaluated run for --tasks [3] in the records, {tmp_path / 'records'}: "
                                  "train them first (or name their records with --records)")


def test_an_ablation_report_needs_the_recipes_own_run(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "ablate_recipe.py"), "--levers", "n_steps", "--report-only",
                          "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip().endswith(
        f"ablate_recipe: the recipe's own run has no evaluation in {tmp_path / 'out' / 'runs' / '4tasks' / 'seed0'}: "
        "train it first (tools/reproduce_table1.py, or this tool without --report-only)")
    assert not (tmp_path / "out" / "ablation.md").exists()


def test_an_ablation_report_covers_the_levers_scored_so_far(toy_reproduction, tmp_path, run_main):
    runs = toy_reproduction / "runs"  # the recipe's run (2 tasks, seed 0) is scored; no lever has trained
    out = run_main(ablate_recipe.main, "ablate_recipe.py", "--levers", "n_steps", "gamma_095", "--tasks", "2", "--report-only",
                   "--runs", runs, "--records", toy_reproduction / "out" / "runs", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    assert (f"ablate_recipe: no evaluation yet for n_steps, gamma_095 (in {toy_reproduction / 'out' / 'runs' / 'ablation'}); "
            "their rows are left out") in out.stderr
    table = json.loads((tmp_path / "ablation.json").read_text())
    assert list(table) == ["none (the recipe)", "levers_missing"] and table["levers_missing"] == ["n_steps", "gamma_095"]
    recipe = json.loads((runs / "2tasks" / "seed0" / "evaluate" / "eval.json").read_text())["2"]
    assert table["none (the recipe)"]["0"] == recipe["0"]
    markdown = (tmp_path / "ablation.md").read_text()
    assert "| none (the recipe) | `-` | 1 | " in markdown and "| n_steps |" not in markdown
    assert "- Not trained and scored yet: n_steps, gamma_095." in markdown
    assert "python tools/ablate_recipe.py --levers n_steps gamma_095 --tasks 2 " in markdown
    every = run_main(ablate_recipe.main, "ablate_recipe.py", "--tasks", "2", "--report-only", "--runs", runs,
                     "--records", toy_reproduction / "out" / "runs", "--out", tmp_path)
    assert every.returncode == 0, every.stderr  # no --levers: every lever, and the command says none
    assert "python tools/ablate_recipe.py --tasks 2 --seed 0 " in (tmp_path / "ablation.md").read_text()


@pytest.mark.parametrize("tool, flags, message", [
    (reproduce_table1, ["--replications", "150"], "reproduce_table1: --replications 150: must be a positive multiple of 100"),
    (reproduce_table1, ["--check-replications", "50"], "reproduce_table1: --check-replications 50: must be a positive multiple of 100"),
    (reproduce_table1, ["--paper-preset", "5"], "reproduce_table1: --paper-preset [5]: the paper's Table 1 has 2, 3 and 4 tasks only"),
    (reproduce_table1, ["--frames", "100", "optim.nosuchkey=1"], "reproduce_table1: Could not override 'optim.nosuchkey'."),
    (ablate_recipe, ["--tasks", "7"], "ablate_recipe: --tasks [7]: the paper's Table 1 has 2, 3 and 4 tasks only"),
    (ablate_recipe, ["--replications", "0"], "ablate_recipe: --replications 0: must be a positive multiple of 100"),
    (ablate_recipe, ["--frames", "10", "optim.nosuchkey=1"], "ablate_recipe: Could not override 'optim.nosuchkey'."),
])
def test_bad_options_are_refused_before_anything_trains_or_is_written(tmp_path, run_main, tool, flags, message):
    out = run_main(tool.main, tool.__file__, *flags, "--runs", tmp_path / "runs", "--out", tmp_path / "out")
    assert out.returncode == 1 and out.stderr.startswith(message), out.stderr
    assert "Traceback" not in out.stderr and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("tool", [reproduce_table1, ablate_recipe])
def test_jobs_below_one_is_a_usage_error(tmp_path, run_main, tool):
    out = run_main(tool.main, tool.__file__, "--jobs", "0", "--runs", tmp_path / "runs", "--out", tmp_path / "out")
    assert out.returncode == 2 and out.stderr.splitlines()[-1] == (
        f"{Path(tool.__file__).name}: error: argument --jobs: 0: must be at least 1")
    assert list(tmp_path.iterdir()) == []


def test_a_refused_keep_shipped_report_writes_nothing(toy_reproduction, tmp_path, run_main):
    out = run_main(reproduce_table1.main, TOOL, "--tasks", "2", "--seeds", "0", "1", "--report-only", "--keep-shipped", "2",
                   "--records", toy_reproduction / "out" / "runs", "--out", tmp_path)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (f"reproduce_table1: --keep-shipped [2]: {tmp_path / 'table1_check.json'} must hold the check "
                                  "of 500 replications, seed 0, to carry it over")
    assert list(tmp_path.iterdir()) == []  # no table1.json or curves before the refusal


def test_a_damaged_check_file_is_one_message_and_nothing_written(toy_reproduction, tmp_path, run_main):
    check = tmp_path / "table1_check.json"
    check.write_text('{"eval": ')
    out = run_main(reproduce_table1.main, TOOL, "--tasks", "2", "--seeds", "0", "1", "--report-only", "--keep-shipped", "2",
                   "--records", toy_reproduction / "out" / "runs", "--out", tmp_path)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.startswith(f"reproduce_table1: --keep-shipped [2]: {check}: not readable JSON (JSONDecodeError: ")
    assert list(tmp_path.iterdir()) == [check] and check.read_text() == '{"eval": '
