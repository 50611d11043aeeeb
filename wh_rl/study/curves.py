"""A training run's learning curves: its CSV logs and config read back (a run directory, or its
record), and plotted like the paper's Figures 6-8 (needs matplotlib: ``pip install -e .[plot]``).
``tools/plot_curves.py`` plots any run; the Table 1 report plots its best seeds."""

from __future__ import annotations

from pathlib import Path

import yaml
from omegaconf import OmegaConf

from wh_rl.common.atomic import atomic_output
from wh_rl.common.errors import UserError
from wh_rl.warehouse.metrics import FT_THRESHOLDS

COLORS = {0: "tab:blue", 5: "tab:orange", 10: "tab:green", 15: "tab:red"}


class CurveError(UserError, ValueError):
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
    ``config.yaml`` of a run's record (``wh_rl.study.records.write_record``)."""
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


def plot_run(run: Path, out: Path) -> Path:
    """The run's curves as one PNG at ``out``: the share of replications within 0/5/10/15 ft of the
    closest task per 100 replications, dashed for the training (exploration) replications, solid for
    the greedy evaluations made during training."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = run_config(run)
    scalars = run / "logs" / "scalars"
    if not (scalars / "train" / "within_0ft.csv").is_file():
        raise CurveError(f"{run}: no training curves in {scalars} (train with logger.backend=csv)")
    figure, axes = plt.subplots(figsize=(8, 4.5), dpi=120)
    for ft in FT_THRESHOLDS:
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
    axes.set_title(f"{cfg['task_count']} tasks, layout {layout}, seed {cfg['seed']}")
    figure.tight_layout()
    try:
        with atomic_output(out, "wb") as stream:
            figure.savefig(stream, format="png")
    finally:
        plt.close(figure)
    return out
