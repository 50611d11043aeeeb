"""Checkpoints written atomically (temp file, then rename) and read back with clear errors; the policy a
checkpoint plays, read without building the training loss; the replay buffer beside a checkpoint
(``checkpoint.buffer=true``, TorchRL's storage checkpointing)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import torch

from wh_rl.common.atomic import atomic_output
from wh_rl.common.errors import UserError

CHECKPOINT_NAME = "checkpoint.pt"
FORMAT_VERSION = 1
BUFFER_NAME = "replay_buffer"
"""The folder beside ``checkpoint.pt`` that ``checkpoint.buffer=true`` dumps the replay buffer into."""
_BUFFER_MARK = "wh_rl_frames.json"
ONLINE_PREFIX = "value_network_params."
"""Where ``DQNLoss``'s state keeps the online network's parameters: the actor's own, under this prefix."""


class CheckpointError(UserError, ValueError):
    """A checkpoint that is missing or cannot be read; the message names the path."""


def save_checkpoint(path: Path, payload: dict) -> Path:
    """Write ``payload`` to ``path`` so that a killed process leaves either the old
    file or the new one, never a partial file."""
    with atomic_output(path, "wb") as stream:
        torch.save({"format_version": FORMAT_VERSION, **payload}, stream)
    return path


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or the ``checkpoint.pt`` inside a run directory."""
    path = Path(path).expanduser()
    if path.is_dir():
        path = path / CHECKPOINT_NAME
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Read a checkpoint written by ``save_checkpoint`` (file or run directory)."""
    path = resolve_checkpoint(path)
    try:
        payload = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as err:  # torch raises several types for a corrupt file
        raise CheckpointError(f"{path}: not a readable wh_rl checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: not a wh_rl checkpoint of format version {FORMAT_VERSION}")
    return payload


def policy_state(checkpoint: dict, weights: str | None = None) -> dict:
    """The state dict of the greedy policy a checkpoint plays, for ``make_actor``'s actor: a model file's
    ``actor``; a training checkpoint's weight average (``optim.ema_decay``) unless ``weights`` is
    ``online``; else the online parameters inside its loss module's state, read without building the loss."""
    if "actor" in checkpoint:
        return checkpoint["actor"]
    if "weight_average" in checkpoint and weights != "online":
        return checkpoint["weight_average"]["actor"]
    return {key.removeprefix(ONLINE_PREFIX): value for key, value in checkpoint["loss_module"].items()
            if key.startswith(ONLINE_PREFIX)}


def save_buffer(buffer, run_dir: Path, frames: int) -> Path:
    """Dump ``buffer`` (storage, writer cursor, sampler) to ``<run_dir>/replay_buffer`` with TorchRL's
    ``dumps``, marked with the action steps it holds data up to: written beside the final folder and
    swapped in, so a killed process leaves the previous dump or the new one, never half of one."""
    final = run_dir / BUFFER_NAME
    partial, previous = final.with_name(final.name + ".partial"), final.with_name(final.name + ".previous")
    for leftover in (partial, previous):
        shutil.rmtree(leftover, ignore_errors=True)
    buffer.dumps(partial)
    (partial / _BUFFER_MARK).write_text(json.dumps({"frames": frames}))
    if final.exists():
        final.rename(previous)
    partial.rename(final)
    shutil.rmtree(previous, ignore_errors=True)
    return final


def load_buffer(buffer, run_dir: Path, frames: int) -> str | None:
    """Restore the dump ``save_buffer`` left in ``run_dir`` into ``buffer``; None when done, else why not
    (no dump, or one from another moment than the checkpoint's ``frames``: a process killed between
    writing the two)."""
    folder = run_dir / BUFFER_NAME
    previous = folder.with_name(folder.name + ".previous")  # a process killed between save_buffer's renames
    if not (folder / _BUFFER_MARK).is_file() and (previous / _BUFFER_MARK).is_file():
        folder = previous
    if not (folder / _BUFFER_MARK).is_file():
        return f"{run_dir / BUFFER_NAME}: no saved replay buffer"
    try:
        saved = json.loads((folder / _BUFFER_MARK).read_text())["frames"]
    except (ValueError, KeyError, TypeError) as err:
        return f"{folder / _BUFFER_MARK}: unreadable ({type(err).__name__}: {err})"
    if saved != frames:
        return f"{folder}: holds the buffer at {saved:,} action steps, the checkpoint is at {frames:,}"
    buffer.loads(folder)
    return None


def checkpoints_or_exit(tool: str, runs: list[Path]) -> list[Path]:
    """The checkpoint file of each of ``runs`` (files or run directories), every one resolved before
    a tool plays the first; a missing one ends the tool with ``<tool>: <path>: checkpoint not found``."""
    try:
        return [resolve_checkpoint(run) for run in runs]
    except CheckpointError as err:
        sys.exit(f"{tool}: {err}")
