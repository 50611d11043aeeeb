"""A trained policy as a greedy actor: read from a checkpoint or model file (``load_actor``), set up to play on
its own map or on others (``with_fixed_task_count``, ``on_other_maps``, ``greedy_on_own_map``), and written
as a small model file (``export_model``, ``save_model``). The decision (``wh_rl.decision``) and the
evaluation (``wh_rl.learner.evaluation``) both build on these."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from wh_rl.config import Config, ConfigError, config_from_saved
from wh_rl.learner.checkpoint import CheckpointError, load_checkpoint, policy_state, save_checkpoint
from wh_rl.learner.models import make_actor
from wh_rl.warehouse.factory import input_frame, make_env


def load_actor(checkpoint: dict, cfg: Config, env, weights: str | None = None):
    """The trained policy as a greedy ``QValueActor`` (``wh_rl.learner.checkpoint.policy_state``: a model
    file's network, a training checkpoint's weight average or online network; no loss module is built).
    ``weights`` (``average``, ``online``) picks one of a checkpoint's two; a ``ConfigError`` names what the
    checkpoint lacks, a ``CheckpointError`` (one line) a network that does not fit the map or model."""
    if weights is not None and "actor" in checkpoint:
        raise ConfigError(f"weights={weights}: a model file keeps only the policy it plays; give a training "
                          "run's checkpoint.pt")
    if weights == "average" and "weight_average" not in checkpoint:
        raise ConfigError("weights=average: the checkpoint keeps no weight average (it trained with "
                          "optim.ema_decay=0)")
    actor = make_actor(cfg, env)
    try:
        actor.load_state_dict(policy_state(checkpoint, weights))
    except RuntimeError as err:  # a size mismatch: another map size or network
        first = next((line.strip() for line in str(err).splitlines() if "size mismatch" in line),
                     str(err).splitlines()[0])
        layout = env.base_env.layouts[0]
        raise CheckpointError(f"the checkpoint's network does not fit layout {cfg.layout.name!r} "
                              f"({layout.height}x{layout.width}): {first}") from None
    return actor


def greedy_on_own_map(path: str | Path, num_envs: int, seed: int, precision: str | None = None):
    """``(cfg, env, actor)`` for playing the model or checkpoint at ``path`` on fresh scenarios
    of its own map: its config, ``num_envs`` ``make_env`` envs seeded ``seed`` and its greedy
    actor, on the CPU; ``precision`` (``fp32``, ``bf16``) plays it in another than it trained in."""
    checkpoint = load_checkpoint(path)
    cfg = config_from_saved(checkpoint["config"], source=str(path))
    cfg.device = "cpu"
    cfg = with_fixed_task_count(cfg)
    if precision is not None:
        cfg.model = replace(cfg.model, precision=precision)
    env = make_env(cfg, num_envs=num_envs, seed=seed)
    return cfg, env, load_actor(checkpoint, cfg, env)


def with_fixed_task_count(cfg: Config) -> Config:
    """``cfg`` whose replications all have ``task_count`` tasks, as Table 1 counts them and as a decision
    is handed them, whatever ``env.min_task_count`` it trained with."""
    return replace(cfg, env=replace(cfg.env, min_task_count=None))


def on_other_maps(cfg: Config) -> Config:
    """``cfg`` for playing its policy on a map it was not trained on (``make_env(...,
    layout=...)``): the paper's CNN sees the map padded with walls to its input frame
    (a larger map is a ``LayoutError``), the fully convolutional networks see it as it is; no curriculum."""
    frame = list(input_frame(cfg)) if cfg.model.name == "paper_cnn" else None
    return replace(cfg, env=replace(cfg.env, frame=frame, layout_sampling="fixed", curriculum_frames=0))


def export_model(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the greedy policy of a training checkpoint as a small model file (config,
    online network, training counters and last evaluation; no optimizer or target
    network), readable wherever a checkpoint is (``wh_rl.evaluate``, ``TaskSelector``)."""
    saved = load_checkpoint(checkpoint)
    cfg = config_from_saved(saved["config"], source=str(checkpoint))
    cfg.device = "cpu"
    actor = load_actor(saved, cfg, make_env(cfg, num_envs=1))
    return save_model(out, saved["config"], actor, **{key: saved[key] for key in ("progress", "last_eval") if key in saved})


def save_model(out: str | Path, config: dict, actor, **extra) -> Path:
    """Write the model file format ``load_actor`` reads: ``config`` (a saved ``Config`` dict), the
    greedy ``actor``'s state and ``extra`` entries (``progress``, ``last_eval``), atomically."""
    return save_checkpoint(Path(out), {**extra, "config": config, "actor": actor.state_dict(), "finished": True,
                                       "model_only": True})
