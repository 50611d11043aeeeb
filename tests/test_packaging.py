"""The config is found from a built wheel, not only from a checkout or an editable install."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_ships_the_config(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    wheel = next(tmp_path.glob("wh_rl-*.whl"))
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
    )
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    where = subprocess.run(
        [sys.executable, "-c", "import wh_rl, wh_rl.common.paths as p; print(wh_rl.__file__); print(p.config_dir())"],
        cwd=tmp_path, env=env, capture_output=True, text=True, check=True,
    ).stdout.split()
    assert where == [str(site / "wh_rl" / "__init__.py"), str(site / "wh_rl" / "conf")]
    for layout in ("wh_rl_layout.json", "wh_rl_shift_layout.json"):  # the Foxglove layouts travel too
        shipped = site / "wh_rl" / "conf" / "foxglove" / layout
        assert shipped.read_bytes() == (ROOT / "conf" / "foxglove" / layout).read_bytes()
    out = subprocess.run(
        [sys.executable, "-m", "wh_rl.train", "experiment=smoke", "layout=crossdock", "--cfg", "job"],
        cwd=tmp_path, env=env, capture_output=True, text=True,
    )
    assert out.returncode == 0, out.stderr
    assert "experiment: smoke" in out.stdout and "name: crossdock" in out.stdout and "name: paper_cnn" in out.stdout
