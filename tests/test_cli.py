"""The ``firl`` command: train / resume / evaluate / compare, bad input, wandb offline, Ray."""

from __future__ import annotations

import csv
import importlib.util
import os

import pytest

from conftest import SHORT, TINY
from firl_torchrl.cli import main


def test_train_writes_run_folder_then_resume_and_evaluate(tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "method=firl", f"run_dir={run}", "max_iterations=2", *TINY, SHORT]
    assert main(args) == 0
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


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("content", [b"\x80\x04garbage bytes, not a torch file", b""])
@pytest.mark.parametrize("how", ["evaluate-file", "evaluate-folder", "resume"])
def test_a_file_that_is_not_a_checkpoint_is_one_line_naming_it(
    tmp_path, capsys, monkeypatch, content, how
):
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(content)
    (run / "config.yaml").write_text("seed: 0\n")
    args = {
        "evaluate-file": ["evaluate", f"checkpoint={run / 'checkpoint.pt'}"],
        "evaluate-folder": ["evaluate", f"checkpoint={run}"],
        "resume": ["train", f"resume={run}"],
    }[how]
    assert main(args) == 2
    err = _one_line_error(capsys)
    assert "not a firl checkpoint" in err and str(run / "checkpoint.pt") in err
    assert args[1] in err  # the parameter and its value
    assert sorted(p.name for p in run.iterdir()) == ["checkpoint.pt", "config.yaml"]
    assert not (tmp_path / "runs").exists()


def test_evaluate_a_missing_checkpoint_does_not_talk_about_resuming(tmp_path, capsys):
    assert main(["evaluate", f"checkpoint={tmp_path / 'missing.pt'}"]) == 2
    err = _one_line_error(capsys)
    assert "missing.pt" in err and "does not exist" in err and "checkpoint=" in err
    assert "resum" not in err


@pytest.mark.parametrize(
    "args, needle",
    [
        (["methods=[]", "seeds=[0]"], "methods=[] is empty"),
        (["methods=[ppo]", "seeds=[]"], "seeds=[] is empty"),
        (["methods=[ppo]", "seeds=[0]", "collector.total_frames=0"], "collector.total_frames=0"),
        (["methods=[firl]", "seeds=[0]", "method.loss.alpha=1.5"], "method.loss.alpha"),
        (["methods=[firl]", "seeds=[0]", "method.num_quantiles=0"], "method.num_quantiles=0"),
    ],
)
def test_compare_bad_input_is_one_line_before_anything_is_written(
    tmp_path, capsys, monkeypatch, args, needle
):
    monkeypatch.chdir(tmp_path)
    assert main(["compare", *args, "max_iterations=1", *TINY]) == 2
    assert needle in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "override, needles",
    [
        ("collector.total_frames=-5", ["collector.total_frames=-5", ">= 1"]),
        ("collector.total_frames=0", ["collector.total_frames=0", ">= 1"]),
        ("ppo.epochs=0", ["ppo.epochs=0", ">= 1"]),
        ("ppo.epochs=-1", ["ppo.epochs=-1", ">= 1"]),
        ("ppo.mini_batch_size=0", ["ppo.mini_batch_size=0", ">= 1"]),
        ("method.loss.alpha=0", ["method.loss.alpha", "(0, 1]", "got method.loss.alpha=0"]),
        ("method.loss.alpha=1.5", ["method.loss.alpha", "(0, 1]", "1.5"]),
        ("method.num_quantiles=0", ["method.num_quantiles=0", "num_quantiles must be"]),
    ],
)
def test_train_bad_values_are_one_line_and_leave_no_run_folder(
    tmp_path, capsys, monkeypatch, override, needles
):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "method=firl", "max_iterations=1", *TINY, override]) == 2
    err = _one_line_error(capsys)
    for needle in needles:
        assert needle in err, (needle, err)
    assert "InstantiationException" not in err and "full_key" not in err
    assert list(tmp_path.iterdir()) == []


def test_wandb_falls_back_to_offline_without_wandb_mode_or_credentials(tmp_path, monkeypatch):
    """TorchRL's WandbLoggerConfig says offline: False; that is no request to go online."""
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))  # no ~/.netrc credentials
    monkeypatch.setenv("WANDB_CONFIG_DIR", str(tmp_path / "home" / ".config" / "wandb"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = tmp_path / "run"
    assert main(["train", "logger=wandb", f"run_dir={run}", "max_iterations=1", *TINY]) == 0
    offline_runs = list((run / "wandb").glob("offline-run-*"))
    assert offline_runs, f"no offline wandb run under {run}: {os.listdir(run)}"
