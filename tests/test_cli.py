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


@pytest.mark.parametrize(
    "args, lines",
    [
        (["train", "foo=1", "bar=2"], ["'foo'", "'bar'"]),
        # an unknown key beside a make_env override that lacks its +
        (["train", "foo=1", "task.env_kwargs.wind={x:1}"], ["'foo'", "+task.env_kwargs.wind="]),
        (
            ["train", "foo=1", "ppo.epochs=abc", "optim.lrr=3"],
            ["'foo'", "ppo.epochs=abc", "Did you mean 'optim.lr'?"],
        ),
        (["train", "method=fril", "task=Hoper"], ["valid methods", "valid tasks"]),
        (["train", "+foo=1", "+bar=2"], ["+foo", "+bar"]),
        (["train", "foo=1", "+task.env_kwargs.windd=1"], ["'foo'", "['windd']"]),
        (["compare", "methods=[ppo,firl]", "seeds=[0]", "foo=1", "bar=2"], ["'foo'", "'bar'"]),
        (["train", "resume=RUN", "foo=1", "bar=2"], ["'foo'", "'bar'"]),
    ],
)
def test_every_bad_override_at_once_one_line_each_and_exit_2(
    tmp_path, capsys, monkeypatch, tiny_run, args, lines
):
    """Two typos (or more) give one line per bad override and exit 2, as one typo does: no
    hydra traceback, nothing trained, nothing written."""
    monkeypatch.chdir(tmp_path)
    import firl_torchrl.recipes

    def no_training(cfg):
        raise AssertionError("a usage error must stop before training")

    monkeypatch.setattr(firl_torchrl.recipes, "train", no_training)
    args = [a.replace("RUN", str(tiny_run)) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == len(lines), err
    for line, needle in zip(err, lines):
        assert line.startswith(f"firl {args[0]}: ") and needle in line, (needle, line)
    assert not any("Traceback" in line or "hydra" in line.lower() for line in err), err
    assert list(tmp_path.iterdir()) == []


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
        (
            ["methods=[firl_nested]", "seeds=[0]", "method.num_quantiles=0"],
            "method.num_quantiles=0",
        ),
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
    method = "firl_nested" if "num_quantiles" in override else "firl"  # firl has no quantiles
    assert main(["train", f"method={method}", "max_iterations=1", *TINY, override]) == 2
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


# ---------------------------------------------------------------- a new user's command line
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One tiny trained run folder (DirectionalTerrain, 100-step episodes), shared by the tests."""
    run = tmp_path_factory.mktemp("cli") / "run"
    assert main(["train", "method=ppo", f"run_dir={run}", "max_iterations=1", *TINY, SHORT]) == 0
    return run


@pytest.mark.parametrize(
    "spelling, modes",
    [
        ("false", ["stochastic"]),
        ("False", ["stochastic"]),
        ("no", ["stochastic"]),
        ("off", ["stochastic"]),
        ("0", ["stochastic"]),
        ("true", ["deterministic"]),
        ("yes", ["deterministic"]),
        ("both", ["deterministic", "stochastic"]),
    ],
)
def test_evaluate_deterministic_takes_every_bool_spelling(tiny_run, capsys, spelling, modes):
    assert (
        main(["evaluate", f"checkpoint={tiny_run}", "episodes=4", f"deterministic={spelling}"]) == 0
    )
    printed = [ln.split(":")[0] for ln in capsys.readouterr().out.splitlines() if "success" in ln]
    assert printed == modes


@pytest.mark.parametrize(
    "args, needles",
    [
        (["evaluate", "checkpoint=RUN", "deterministic=maybe"], ["deterministic=maybe", "both"]),
        (["evaluate", "checkpoint=RUN", "episodes=0"], ["episodes=0", ">= 1"]),
        (["evaluate", "checkpoint=RUN", "seeds=[a]"], ["seeds=[a]", "integers"]),
        (["evaluate", "checkpoint=RUN", "episode=3"], ["unknown arguments", "episodes"]),
        (["evaluate", "episodes=3"], ["checkpoint="]),
        (["evaluate", "RUN"], ["expected key=value"]),
        (["train", "seed=abc"], ["seed=abc", "must be an integer", "seed=0"]),
        (["train", "ppo.epochs=abc"], ["ppo.epochs=abc", "Integer"]),
        (["train", "oops"], ["expected key=value", "firl train --help"]),
        (["compare", "methods=[ppo]", "seeds=[0]", "episodes=0"], ["episodes=0", ">= 1"]),
        (["compare", "methods=[ppo]", "seeds=[x]"], ["seeds=[x]", "integers"]),
        (["compare", "methods=[ppo]", "seeds=[0]", "jobs=0"], ["jobs=0"]),
        (["compare", "methods=[ppo]", "seed=abc"], ["seed=abc", "must be an integer"]),
        (["sweep-slope", "methods=[ppo]", "slopes=[a]"], ["slopes=[a]", "numbers"]),
        (["list", "extra=1"], ["no arguments"]),
        (["trian"], ["unknown command", "train"]),
        (["--import"], ["--import needs a module"]),
        (["--import", "no_such_module_xyz", "list"], ["no_such_module_xyz"]),
    ],
)
def test_every_usage_error_is_one_line_exit_2_and_writes_nothing(
    tmp_path, capsys, monkeypatch, tiny_run, args, needles
):
    """Each bad input: one line naming it, exit status 2, no run or results folder, and
    nothing trained first (``compare ... episodes=0`` used to train every run, then fail)."""
    monkeypatch.chdir(tmp_path)
    import firl_torchrl.recipes

    def no_training(cfg):
        raise AssertionError("a usage error must stop before training")

    monkeypatch.setattr(firl_torchrl.recipes, "train", no_training)  # what the commands call
    args = [a.replace("RUN", str(tiny_run)) for a in args]
    assert main(args) == 2
    err = _one_line_error(capsys)
    for needle in needles:
        assert needle in err, (needle, err)
    assert "num_envs" not in err
    assert list(tmp_path.iterdir()) == []


def test_every_command_has_help_with_its_keys(capsys):
    from firl_torchrl.cli import COMMANDS

    assert main(["--help"]) == 0
    top = capsys.readouterr().out
    assert all(name in top for name in COMMANDS) and "--import" in top
    for name, cmd in COMMANDS.items():
        for flag in ("--help", "-h"):
            assert main([name, flag]) == 0, name
            out = capsys.readouterr().out
            assert out.startswith(f"usage: firl {name}"), out[:80]
            for key in cmd.keys:
                assert f"  {key}" in out, (name, key)
    assert main(["train", "--help"]) == 0
    out = capsys.readouterr().out  # the recipe's keys with their defaults, from the schema
    for line in ("collector.total_frames=1000000", "ppo.epochs=10", "seed=0", "method=ppo"):
        assert line in out, line
    assert main(["train", "method=firl", "--help"]) == 0  # the keys of the recipe asked for
    assert "method.name=firl" in capsys.readouterr().out
    assert main(["train", "--help", "--all"]) == 0  # every key of the composed recipe
    assert "method.name=ppo" in capsys.readouterr().out
    assert main(["help", "evaluate"]) == 0
    assert "deterministic=" in capsys.readouterr().out


def test_firl_help_prints_without_importing_torch():
    import subprocess
    import sys

    code = (
        "import sys; from firl_torchrl.cli import main; rc = main(['--help']); "
        "heavy = sorted(m for m in ('torch', 'torchrl', 'tensordict', 'hydra') if m in sys.modules); "
        "print('HEAVY', heavy); sys.exit(rc)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "usage: firl" in done.stdout and "HEAVY []" in done.stdout, done.stdout[-300:]


def test_budget_is_rounded_up_to_whole_batches_and_said_in_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", f"run_dir={run}", *TINY, SHORT, "collector.total_frames=100"]
    assert main(args) == 0  # 100 frames at 64 per batch: 2 batches, 128 frames
    out = capsys.readouterr()
    assert "frames: 128" in out.out
    notes = [ln for ln in out.err.splitlines() if "total_frames" in ln]
    assert notes == [
        "note: collector.total_frames=100 is not a multiple of collector.frames_per_batch=64; "
        "training 128 frames (2 batches)."
    ]
    assert (
        main(["train", f"run_dir={tmp_path / 'whole'}", *TINY, "collector.total_frames=128"]) == 0
    )
    assert "total_frames" not in capsys.readouterr().err  # a whole number of batches: no note


def test_ctrl_c_writes_the_checkpoint_exits_130_and_resume_counts_the_budget(
    tmp_path, capsys, monkeypatch
):
    """Ctrl-C in the middle of iteration 3 (after its batch was collected): the checkpoint holds
    2 iterations and their 128 frames, the command exits 130, and the resumed run ends at the
    budget, 5 x 64 = 320 frames (the interrupted batch used to be counted twice)."""
    import importlib

    import torch

    train_module = importlib.import_module("firl_torchrl.recipes.train")

    run = tmp_path / "run"
    calls = []
    real = train_module._update_epoch

    def interrupt_in_iteration_3(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(train_module, "_update_epoch", interrupt_in_iteration_3)
    args = ["train", f"run_dir={run}", *TINY, SHORT, "collector.total_frames=320"]
    assert main(args) == 130
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    assert (ckpt["iteration"], ckpt["frames"]) == (2, 128)
    assert "resume with resume=" in capsys.readouterr().out
    monkeypatch.setattr(train_module, "_update_epoch", real)
    assert main(["train", f"resume={run}"]) == 0
    assert "iterations: 5  frames: 320" in capsys.readouterr().out


def test_no_known_torchrl_warning_and_no_nan_in_the_bar(recwarn):
    """The nested-TransformedEnv notice (once per process) is answered where the envs are
    wrapped; the bar shows "-" until an episode has ended."""
    import torchrl.envs.transforms._base as tbase

    from firl_torchrl.envs import make_env
    from firl_torchrl.evaluation.evaluate import prepare_env
    from firl_torchrl.recipes import compose, graph
    from firl_torchrl.recipes.train import _shown

    monkey = pytest.MonkeyPatch()
    monkey.setattr(tbase, "_AUTO_UNWRAP_WARNING_EMITTED", False)
    try:
        graph.make_env_factory(compose(list(TINY)), 0)().close()
        prepare_env(make_env("DirectionalTerrain", num_envs=2)).close()
    finally:
        monkey.undo()
    assert not [w for w in recwarn if "Nested TransformedEnvs" in str(w.message)]
    assert _shown(float("nan"), ".2f") == "-" and _shown(None, ".3g") == "-"
    assert _shown(0.5, ".2f") == "0.50"
