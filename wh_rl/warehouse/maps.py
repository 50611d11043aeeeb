"""Where a map comes from: a group option of ``conf/layout/`` by name, a map file, a generator's parameters,
or a ``layout`` config node (``layout_from_config``).

A map file is either YAML (``name``, ``cell_ft``, ``map``: the same format as the options of the Hydra
group ``conf/layout/``; or ``generator`` parameters instead of a ``map``) or a plain-text file holding only
the ASCII map. ``load_layout`` accepts a group option name or a path. The format itself is
``wh_rl.warehouse.layout``.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from wh_rl.common.paths import config_dir
from wh_rl.config import ConfigError, GeneratorConfig
from wh_rl.warehouse.generator import generate_layout
from wh_rl.warehouse.layout import DEFAULT_CELL_FT, Layout, LayoutError, parse_layout

MAP_SUFFIXES = (".yaml", ".yml", ".txt", ".map")
FILE_OPTION = "file"
"""The ``layout`` option that stands for a user's map file (``layout.path``), not a map."""


def available_layouts() -> list[str]:
    """Names of the maps shipped in the Hydra group ``layout`` (every option but ``file``)."""
    return sorted(p.stem for p in (config_dir() / "layout").glob("*.yaml") if p.stem != FILE_OPTION)


def load_layout(name_or_path: str | Path) -> Layout:
    """Load a layout by group option name (``paper``) or from a map file path."""
    text = str(name_or_path)
    path = Path(text).expanduser()
    looks_like_path = path.suffix in MAP_SUFFIXES or "/" in text or "\\" in text or path.exists()
    if not looks_like_path:
        candidate = config_dir() / "layout" / f"{text}.yaml"
        if not candidate.is_file():
            raise LayoutError(
                f"unknown layout '{text}': choose one of {', '.join(available_layouts())} "
                "or give the path of a map file"
            )
        path = candidate
    return read_layout_file(path)


def read_layout_file(path: Path) -> Layout:
    """Parse a YAML or plain-text map file."""
    source = str(path)
    if not path.is_file():
        raise LayoutError(f"{source}: layout file not found")
    raw = path.read_text(encoding="utf-8")
    if not raw.strip():
        raise LayoutError(f"{source}: layout file is empty")
    if path.suffix in (".yaml", ".yml"):
        try:
            doc = yaml.safe_load(raw)
        except yaml.YAMLError as err:
            raise LayoutError(f"{source}: not valid YAML ({err})") from None
        if isinstance(doc, dict) and doc.get("map") is None and isinstance(doc.get("generator"), dict):
            return _generated(doc, source)
        if not isinstance(doc, dict) or not isinstance(doc.get("map"), str):
            raise LayoutError(f"{source}: a YAML layout needs a 'map' string (the ASCII map)")
        name = str(doc.get("name") or path.stem)
        cell_ft = doc.get("cell_ft", DEFAULT_CELL_FT)
        return parse_layout(doc["map"], name=name, cell_ft=cell_ft, source=source)
    return parse_layout(raw, name=path.stem, source=source)


def _generated(doc: dict, source: str) -> Layout:
    """A map file that holds ``generator`` parameters instead of a ``map``."""
    try:
        cfg = GeneratorConfig(**doc["generator"])
    except TypeError as err:
        raise LayoutError(f"{source}: bad generator parameters ({err})") from None
    except ConfigError as err:
        raise LayoutError(f"{source}: {err}") from None
    return generate_layout(cfg, cell_ft=doc.get("cell_ft", DEFAULT_CELL_FT))


def layout_from_config(cfg) -> Layout:
    """The ``Layout`` a ``layout`` config node describes.

    ``path`` (a user's map file, YAML or plain text) wins; then ``generator`` (a
    seeded generated map); then the inline ``map`` of the group option; otherwise the
    option ``name`` is looked up.
    """
    if cfg.path:
        return load_layout(cfg.path)
    if cfg.name == FILE_OPTION:
        raise LayoutError(f"layout={FILE_OPTION}: give the map file as layout.path=<file>")
    if cfg.generator is not None:
        return generate_layout(cfg.generator, cell_ft=cfg.cell_ft)
    if cfg.map:
        source = str(config_dir() / "layout" / f"{cfg.name}.yaml")
        return parse_layout(cfg.map, name=cfg.name, cell_ft=cfg.cell_ft, source=source)
    return load_layout(cfg.name)
