"""Learning curves like the paper's Figures 6-8, from training runs' CSV logs.

For each run directory (``python -m wh_rl.train`` output with the CSV logger): the
share of replications within 0/5/10/15 ft of the closest task, per 100 replications.
Dashed: the training (exploration, epsilon-greedy) replications; solid: the greedy
evaluations (exploitation, epsilon = 0) made during training. One PNG per task count,
``curves_<k>tasks.png`` (``curves_<k>tasks_seed<s>.png`` when several runs share one).

    python tools/plot_curves.py outputs/2026-12-14/02-00-00 --out docs/results
    python tools/plot_curves.py runs/table1/* --out docs/results

Needs matplotlib: ``pip install -e .[plot]``.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import yaml
from omegaconf import OmegaConf

from wh_rl.atomic import atomic_output

FT = (0, 5, 10, 15)
COLORS = {0: "tab:blue", 5: "tab:orange", 10: "tab:green", 15: "tab:red"}


class CurveError(ValueError):
    """A run directory without what the plot needs; the message names the path."""


def read_scalar(path: Path) -> tuple[list[int], list[float]]:
    """``step,value`` rows of a TorchRL CSV logger file."""
    steps, values = [], []
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise CurveError(f"{path}: not a text CSV file ({err.reason} at byte {err.start})") from None
    for number, line in enumerate(text.splitlines(), 1):
        try:
            step, value = line.split(",")
            steps.append(int(float(step)))
            values.append(float(value))
        except ValueError:
            raise CurveError(f"{path}: line {number} is not 'step,value': {line!r}") from None
    return steps, values


def run_config(run: Path) -> dict:
    """The run's composed config: Hydra's ``.hydra/config.yaml`` of a run directory, or the
    ``config.yaml`` of a run's record (``tools/reproduce_table1.py``)."""
    for path in (run / ".hydra" / "config.yaml", run / "config.yaml"):
        if path.is_file():
            try:
                cfg = OmegaConf.to_container(OmegaConf.load(path))
            except (yaml.YAMLError, UnicodeDecodeError) as err:
                raise CurveError(f"{path}: not a readable YAML config ({type(err).__name__})") from None
            missing = [key for key in ("task_count", "seed") if not isinstance(cfg, dict) or key not in cfg]
            if missing:
                raise CurveError(f"{path}: no {' or '.join(map(repr, missing))} key: not a wh_rl.train config")
            return cfg
    raise CurveError(f"{run}: not a wh_rl.train run directory or run record (no .hydra/config.yaml or config.yaml)")


def plot_run(run: Path, out: Path, title_extra: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = run_config(run)
    scalars = run / "logs" / "scalars"
    if not (scalars / "train" / "within_0ft.csv").is_file():
        raise CurveError(f"{run}: no training curves in {scalars} (train with logger.backend=csv)")
    figure, axes = plt.subplots(figsize=(8, 4.5), dpi=120)
    for ft in FT:
        steps, values = read_scalar(scalars / "train" / f"within_{ft}ft.csv")
        axes.plot(steps, values, "--", color=COLORS[ft], linewidth=1, label=f"{ft} ft, exploration")
        evals = scalars / "eval" / f"within_{ft}ft.csv"
        if evals.is_file():
            steps, values = read_scalar(evals)
            axes.plot(steps, values, "-", color=COLORS[ft], linewidth=2, marker=".", label=f"{ft} ft, greedy")
    axes.set_xlabel("training replications")
    axes.set_ylabel("% of replications within X ft of the closest task")
    axes.set_ylim(0, 100)
    axes.grid(alpha=0.3)
    axes.legend(ncol=2, fontsize=8, loc="lower right")
    layout = cfg.get("layout", {}).get("name", "?")
    axes.set_title(f"{cfg['task_count']} tasks, layout {layout}, seed {cfg['seed']}{title_extra}")
    figure.tight_layout()
    try:
        with atomic_output(out, "wb") as stream:
            figure.savefig(stream, format="png")
    finally:
        plt.close(figure)
    return out


def output_names(runs: list[Path]) -> list[str]:
    configs = [run_config(run) for run in runs]
    shared = Counter(cfg["task_count"] for cfg in configs)
    return [f"curves_{cfg['task_count']}tasks" + (f"_seed{cfg['seed']}" if shared[cfg["task_count"]] > 1 else "")
            + ".png" for cfg in configs]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="wh_rl.train run directories")
    parser.add_argument("--out", type=Path, default=Path("."), help="folder for the PNG files")
    args = parser.parse_args(argv)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("plot_curves: matplotlib is not installed (pip install -e .[plot])", file=sys.stderr)
        return 2
    try:
        names = output_names(args.runs)
        if len(set(names)) < len(names):
            raise CurveError("two runs share a task count and a seed; plot them separately")
        for run, name in zip(args.runs, names):
            print(plot_run(run, args.out / name))
    except (CurveError, OSError, KeyError) as err:
        print(f"plot_curves: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
