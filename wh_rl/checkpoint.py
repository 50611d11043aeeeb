"""Checkpoints written atomically (temp file, then rename) and read back with clear errors."""

from __future__ import annotations

from pathlib import Path

import torch

from wh_rl.atomic import atomic_output

CHECKPOINT_NAME = "checkpoint.pt"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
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
