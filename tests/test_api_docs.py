"""``make docs``: the API reference builds from the docstrings (pdoc) and documents the API."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_api_reference_builds_and_documents_the_public_names(tmp_path):
    pytest.importorskip("pdoc")  # the dev extra installs it
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), *sys.path])}
    done = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "build_api.py"), str(tmp_path / "api")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "does not resolve" not in done.stderr, done.stderr  # the lazy names are documented
    assert "Error parsing type annotation" not in done.stderr or all(
        "BaseCollector" in ln or "_AcceptedKeys" in ln or "Writer._storage" in ln
        for ln in done.stderr.splitlines()
        if "Error parsing" in ln
    ), done.stderr
    api = tmp_path / "api"
    assert (api / "index.html").is_file()
    pages = {p.relative_to(api).as_posix() for p in api.rglob("*.html")}
    for page in (
        "geometry",
        "risk",
        "exact",
        "transforms",
        "modules",
        "objectives",
        "envs",
        "evaluation",
    ):
        assert f"firl_torchrl/{page}.html" in pages, sorted(pages)
    top = (api / "firl_torchrl.html").read_text(encoding="utf-8")
    assert "FinslerTransform" in top and "MujocoKinematics" in top
    assert "~firl_torchrl" not in top and "~torchrl" not in top  # Sphinx's ~ is dropped
    objectives = (api / "firl_torchrl" / "objectives.html").read_text(encoding="utf-8")
    for name in (
        "FiRLNestedLoss",
        "QuantileCriticLoss",
        "CVaRGAE",
        "NestedCVaR",
        "CVaRPPOLoss",
        "RiskPremiumGAE",
        "FiRLLoss",
    ):
        assert f'id="{name}"' in objectives, name
    risk = (api / "firl_torchrl" / "risk.html").read_text(encoding="utf-8")
    assert 'id="cvar"' in risk and 'id="two_point_kappa"' in risk
    exact = (api / "firl_torchrl" / "exact.html").read_text(encoding="utf-8")
    assert 'id="value_iteration"' in exact and 'id="TabularMDP"' in exact
