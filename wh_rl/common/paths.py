"""Where the Hydra configuration lives, for a checkout, an editable install and a wheel."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # wh_rl/


def config_dir() -> Path:
    """The ``conf/`` directory.

    A built wheel ships the YAML inside the package (``wh_rl/conf``); a checkout or an
    editable install reads the top-level ``conf/`` next to the package.
    """
    packaged = _PACKAGE_DIR / "conf"
    if (packaged / "config.yaml").is_file():
        return packaged
    return _PACKAGE_DIR.parent / "conf"
