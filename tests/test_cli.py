"""The ``firl`` command: train / resume / evaluate / compare, bad input, wandb offline, Ray."""

from __future__ import annotations

import csv
import importlib.util
import os

import pytest

from firl_torchrl.cli import main

TINY = [
    "task.num_envs=8",
    "collector.frames_per_batch=64",
    "ppo.mini_batch_size=32",
    "ppo.epochs=1",
    "hidden=[16,16]",
    "progress=false",
]


def test_train_writes_run_folder_then_resume_and_evaluate(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "method=firl", f"run_dir={run}", "max_iterations=2", *TINY]) == 0
    assert {"config.yaml", "checkpoint.pt", "logs"} <= {p.name for p in run.iterdir()}
    assert "method:\n  name: firl" in (run / "config.yaml").read_text()
    scalars = list((run / "logs").rglob("train_loss_critic.csv")) or list(
        (run / "logs").rglob("*.csv")
    )
    assert scalars, "CSVLogger wrote no scalars"
    rows = list(csv.reader(open(scalars[0])))
    assert len(rows) == 2  # one row per iteration
    assert main(["train", f"resume={run}", "max_iterations=3"]) == 0
    out = capsys.readouterr().out
    assert "iterations: 3" in out
    assert main(["evaluate", f"checkpoint={run}", "episodes=8"]) == 0
    assert "CVaR_0.1 cost" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["train", "method=fril"], "valid methods"),
        (["train", "task=Hoper"], "valid tasks"),
        (["train", "ppo.lrr=1"], "valid keys there"),
        (["compare", "methods=[ppo,fril]", "seeds=[0]"], "valid methods"),
    ],
)
def test_bad_input_exits_2_naming_the_choices(args, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_resume_without_checkpoint_says_so(tmp_path, capsys):
    assert main(["train", f"resume={tmp_path}"]) == 2
    assert "no checkpoint in" in capsys.readouterr().err


def test_wandb_logger_offline_without_network(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = tmp_path / "run"
    assert main(["train", "logger=wandb", f"run_dir={run}", "max_iterations=2", *TINY]) == 0
    offline_runs = list((run / "wandb").glob("offline-run-*"))
    assert offline_runs, f"no offline wandb run under {run}: {os.listdir(run)}"
    assert list(offline_runs[0].glob("*.wandb"))


@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="ray (extra 'distributed') missing"
)
def test_ray_backend_on_a_local_cluster(tmp_path):
    run = tmp_path / "run"
    rc = main(
        [
            "train",
            "collector=ray",
            "collector.num_workers=2",
            f"run_dir={run}",
            "max_iterations=2",
            "+collector.backend_options.ray_init_config={num_cpus: 2, include_dashboard: false}",
            *TINY,
            "collector.frames_per_batch=128",
        ]
    )
    assert rc == 0
    import torch

    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    assert ckpt["iteration"] == 2 and ckpt["frames"] == 256
