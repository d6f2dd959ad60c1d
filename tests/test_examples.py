"""Every script in examples/ runs as a user runs it (a new process), in under a minute of CPU."""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted(p.name for p in (ROOT / "examples").glob("*.py"))


def _run(name: str, tmp_path: Path) -> str:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), *sys.path])}
    done = subprocess.run(
        [sys.executable, "-W", "error::UserWarning", str(ROOT / "examples" / name)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert done.returncode == 0, done.stderr[-2000:]
    assert cpu < 60.0, f"{name}: {cpu:.1f} s of CPU"
    assert list(tmp_path.iterdir()) == [], "an example wrote into the working folder"
    return done.stdout


def test_every_example_is_tested():
    assert EXAMPLES == ["exact_nested_cvar.py", "own_env_finsler.py", "own_loss_loop.py"]


def test_own_env_finsler(tmp_path):
    out = _run("own_env_finsler.py", tmp_path)
    up, down = map(
        float, re.search(r"F\(x, v\) = ([\d.]+) uphill, F\(x, -v\) = ([\d.]+)", out).groups()
    )
    assert up > down == pytest.approx(1.0, abs=1e-3)  # |v| = 1: the energy term alone downhill


def test_own_loss_loop(tmp_path):
    out = _run("own_loss_loop.py", tmp_path)
    rows = re.findall(r"iteration (\d+): reward ([-+][\d.]+)", out)
    assert [int(i) for i, _ in rows] == [1, 2, 3, 4]


def test_exact_nested_cvar(tmp_path):
    out = _run("exact_nested_cvar.py", tmp_path)
    assert re.search(r"alpha=1\.0 .*-> risky", out) and re.search(r"alpha=0\.1 .*-> safe", out)
