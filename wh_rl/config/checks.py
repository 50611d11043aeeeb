"""The range checks every schema runs in ``__post_init__``, and the error they raise: one message naming the key."""

from __future__ import annotations

from typing import Any

from wh_rl.common.errors import UserError


class ConfigError(UserError, ValueError):
    """A configuration value out of range; the message names the key."""


def require(ok: bool, key: str, value: Any, why: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r}: {why}")


def one_of(choices: tuple[str, ...]) -> str:
    """``("a", "b", "c")`` -> ``"a, b or c"``: the choices as an error message lists them (one alone as it is)."""
    if len(choices) == 1:
        return choices[0]
    return f"{', '.join(choices[:-1])} or {choices[-1]}"


def require_choice(key: str, value: Any, choices: tuple[str, ...]) -> None:
    require(value in choices, key, value, f"must be {one_of(choices)}")


def require_device(key: str, value: str) -> None:
    """A torch device name as the configs take it: ``cpu``, ``cuda``, ``cuda:N`` or ``auto``."""
    require(value in ("auto", "cpu") or value.startswith("cuda"), key, value, "must be cpu, cuda, cuda:N or auto")


def require_range(key: str, bounds: list[int], low: int, high: int) -> None:
    require(len(bounds) == 2 and low <= bounds[0] <= bounds[1] <= high, key, bounds,
             f"must be [min, max] with {low} <= min <= max <= {high}")
