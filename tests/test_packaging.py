"""A non-editable install ships the task data and the hydra recipes (built wheel contents)."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_ships_task_data_and_recipes(tmp_path):
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--quiet",
            "--no-deps",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("firl_torchrl-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for data in (ROOT / "envs").iterdir():  # top-level envs/ links to the package data
        assert f"firl_torchrl/envs/data/{data.name}" in names
    recipes = {
        p.relative_to(ROOT / "recipes").as_posix() for p in (ROOT / "recipes").rglob("*.yaml")
    }
    assert recipes, "no hydra recipes found under recipes/"
    for rel in recipes:
        assert f"firl_torchrl/recipes/conf/{rel}" in names
    assert any(n.endswith("entry_points.txt") for n in names)
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "firl = firl_torchrl.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()
    # the licence (pyproject: MIT) and the PEP 561 marker travel with the wheel
    assert "firl_torchrl/py.typed" in names
    (lic,) = [n for n in names if n.endswith(".dist-info/licenses/LICENSE")]
    assert "MIT License" in zipfile.ZipFile(wheel).read(lic).decode()
    meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
    assert "License-Expression: MIT" in zipfile.ZipFile(wheel).read(meta).decode()
