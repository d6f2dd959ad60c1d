"""Issue 28: every path a user takes ends in a result or a one-line error (exit 2).

The rows of the issue's table, each as the command a user types (``firl_torchrl.cli.main``).
"""

from __future__ import annotations

import importlib

import pytest
import torch

from conftest import SHORT, TINY
from firl_torchrl.cli import main

train_module = importlib.import_module("firl_torchrl.recipes.train")
speed_module = importlib.import_module("firl_torchrl.recipes.speed")


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """A tiny finished ppo run (1 iteration of 64 frames, capped by max_iterations)."""
    run = tmp_path_factory.mktemp("paths") / "run"
    assert main(["train", "method=ppo", f"run_dir={run}", "max_iterations=1", *TINY, SHORT]) == 0
    return run


# ----------------------------------------------------------------------- high rows
@pytest.mark.parametrize(
    "override, needles",
    [
        ("method=firl", ["method 'ppo'", "method=firl", "drop resume="]),
        ("task=SlopedWalker2d-5", ["task 'DirectionalTerrain'", "task=SlopedWalker2d-5"]),
        ("logger=tensorboard", ["own logger 'csv'", "logger=tensorboard"]),
        ("collector=multi", ["own collector", "collector=multi"]),
        ("task.id=SlopedHopper-7.5", ["own task.id 'DirectionalTerrain'"]),
        ("hidden=[8]", ["own hidden [16, 16]", "hidden=[8]"]),
        ("method.critic=nested", ["own method.critic 'scalar'"]),
    ],
)
def test_resume_with_another_method_or_task_is_one_line_exit_2(ppo_run, capsys, override, needles):
    before = sorted(p.name for p in ppo_run.iterdir())
    assert main(["train", f"resume={ppo_run}", override, "max_iterations=2"]) == 2
    err = _one_line_error(capsys)
    for needle in needles:
        assert needle in err, (needle, err)
    assert sorted(p.name for p in ppo_run.iterdir()) == before
    assert torch.load(ppo_run / "checkpoint.pt", weights_only=False)["iteration"] == 1


def test_resume_of_a_firl_run_keeps_the_keys_that_shape_its_event_head(tmp_path, capsys):
    """firl (the risk-premium learner): another event head or event memory is one line, exit 2,
    and the checkpoint is untouched; the run's own value continues it."""
    run = tmp_path / "run"
    assert main(["train", "method=firl", f"run_dir={run}", "max_iterations=1", *TINY, SHORT]) == 0
    capsys.readouterr()
    for override, own in [
        ("method.event_head.net=shared", "own method.event_head.net 'separate'"),
        ("method.event_head.fourier_features=8", "own method.event_head.fourier_features 64"),
        ("method.loss.event_replay=100", "own method.loss.event_replay 0"),
    ]:
        assert main(["train", f"resume={run}", override, "max_iterations=2"]) == 2
        err = _one_line_error(capsys)
        assert own in err and f"drop resume= (firl train {override} ...)" in err, err
        assert torch.load(run / "checkpoint.pt", weights_only=False)["iteration"] == 1
    args = ["train", f"resume={run}", "method=firl", "method.event_head.net=separate"]
    assert main([*args, "max_iterations=2"]) == 0
    assert "iterations: 2" in capsys.readouterr().out


def test_resume_naming_the_runs_own_method_and_task_continues_it(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "method=ppo", f"run_dir={run}", "max_iterations=1", *TINY, SHORT]) == 0
    capsys.readouterr()
    args = ["train", f"resume={run}", "method=ppo", "task=DirectionalTerrain", "logger=csv"]
    args.append("hidden=[16,16]")  # the run's own network: nothing changes
    args.append("max_iterations=2")
    assert main(args) == 0
    assert "iterations: 2" in capsys.readouterr().out


def test_resume_of_a_finished_run_says_so_and_how_to_extend_it(ppo_run, capsys):
    assert main(["train", f"resume={ppo_run}"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "already finished (1 iterations, 64 frames)" in out[0], out
    assert f"resume={ppo_run} max_iterations=11" in out[0]


@pytest.mark.parametrize("logger, package", [("tensorboard", "tensorboard"), ("wandb", "wandb")])
def test_a_logger_without_its_package_is_one_line_before_anything_is_written(
    tmp_path, capsys, monkeypatch, logger, package
):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(train_module, "_importable", lambda module: module != package)
    run = tmp_path / "run"
    assert main(["train", f"logger={logger}", f"run_dir={run}", "max_iterations=1", *TINY]) == 2
    err = _one_line_error(capsys)
    assert f"logger={logger}" in err and f"pip install {package}" in err and "logger=csv" in err
    assert list(tmp_path.iterdir()) == []  # no run folder, not even config.yaml


def test_tensorboard_check_matches_this_machine(tmp_path, capsys, monkeypatch):
    """Without the monkeypatch: the check agrees with whether tensorboard imports here."""
    monkeypatch.chdir(tmp_path)
    if train_module._importable("tensorboard"):
        pytest.skip("tensorboard is installed here")
    assert main(["train", "logger=tensorboard", "max_iterations=1", *TINY]) == 2
    assert "pip install tensorboard" in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "device, needles",
    [
        ("cuda", ["device=cuda", "device=cpu"]),
        ("cuda:1", ["device=cuda:1", "device=cpu"]),
        ("gpu", ["device='gpu'", "not a torch device"]),
    ],
)
def test_a_device_this_torch_lacks_is_one_line_before_anything_is_written(
    tmp_path, capsys, monkeypatch, device, needles
):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["train", f"device={device}", "max_iterations=1", *TINY]) == 2
    err = _one_line_error(capsys)
    for needle in needles:
        assert needle in err, (needle, err)
    assert list(tmp_path.iterdir()) == []


def test_a_device_index_past_the_gpus_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert main(["train", "device=cuda:2", "max_iterations=1", *TINY]) == 2
    assert "only 1 CUDA device(s)" in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------- medium rows
def test_evaluate_defaults_to_the_seeds_compare_evaluates_on(tmp_path, capsys, monkeypatch):
    """``firl evaluate`` of a compare run prints the CVaR of its row in runs.csv (both on seed
    10000 + training seed); ``seeds=`` still chooses others; ``--help`` says so."""
    import csv

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cmp"
    args = ["compare", "methods=[ppo]", "seeds=[3]", "episodes=8", f"out={out}"]
    assert main([*args, "max_iterations=1", *TINY, SHORT]) == 0
    capsys.readouterr()
    row = next(csv.DictReader(open(out / "runs.csv")))
    assert int(row["seed"]) == 3
    assert main(["evaluate", f"checkpoint={out / 'runs' / 'ppo-seed3'}", "episodes=8"]) == 0
    printed = capsys.readouterr().out
    assert "evaluation seeds: [10003]" in printed
    cvar = float(printed.split("CVaR_0.1 cost")[1].split()[0])
    assert cvar == pytest.approx(float(row["cvar_cost"]), abs=1e-3)
    assert (
        main(["evaluate", f"checkpoint={out / 'runs' / 'ppo-seed3'}", "episodes=8", "seeds=[0]"])
        == 0
    )
    assert "evaluation seeds" not in capsys.readouterr().out
    assert main(["evaluate", "--help"]) == 0
    assert "10000 + the run's training seed" in capsys.readouterr().out


def test_a_method_key_on_the_default_method_names_the_methods_that_have_it(capsys, tmp_path):
    """``method.loss.alpha=2`` on the default ppo: the line says which methods have alpha, and
    lists the valid keys without the building-block ones (``_target_``, ``_partial_``)."""
    assert main(["train", "method.loss.alpha=0.2"]) == 2
    err = _one_line_error(capsys)
    assert "method=ppo (the default) has no method.loss.alpha" in err, err
    methods = err.split("the methods that have it: ")[1].split(" (")[0].split(", ")
    assert {"firl", "cvar_ppo", "dist_ppo"} <= set(methods) and "ppo" not in methods
    assert "firl train method=firl method.loss.alpha=..." in err
    shown = err.split("valid keys there: ")[1]
    assert "'_target_'" not in shown and "'_partial_'" not in shown and "'clip_epsilon'" in shown
    assert main(["train", "method.num_quantile=3"]) == 2  # a typo: the close match
    assert "Did you mean 'method.num_quantiles'?" in _one_line_error(capsys)


def test_firl_loss_under_dynamo_calls_no_lru_cache_wrapped_function(recwarn):
    """The nested critic's tail levels: traced without dynamo's lru_cache warning (losses.py),
    and equal to the eager (cached) levels."""
    import warnings

    from firl_torchrl.modules import make_categorical_actor, make_nested_cvar_critic
    from firl_torchrl.objectives import FiRLNestedLoss
    from firl_torchrl.objectives.losses import _tail_levels

    loss = FiRLNestedLoss(
        make_categorical_actor(2, in_features=3), make_nested_cvar_critic(8, in_features=3)
    )
    atoms = torch.zeros(4, 8)
    torch._dynamo.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        traced = torch.compile(loss._nested_levels, backend="eager", fullgraph=True)(atoms)
    messages = [str(w.message) for w in recwarn]
    assert not [m for m in messages if "lru_cache" in m], messages
    torch.testing.assert_close(traced, _tail_levels(8, 0.1, "lower", atoms.dtype, atoms.device))


def test_a_compiled_run_says_so_before_the_compile_starts(tmp_path, capsys, monkeypatch):
    """compile=true with the bar on: one note line before training (the compile itself is
    stubbed here: its cost is what the note is about)."""
    monkeypatch.setattr(speed_module, "check_compile", lambda cfg: bool(cfg.compile))
    monkeypatch.setattr(speed_module, "compile_loss", speed_module.loss_and_total)
    args = ["train", "max_iterations=1", *TINY]
    assert main([*args, "compile=true", "progress=true", f"run_dir={tmp_path / 'c'}"]) == 0
    err = capsys.readouterr().err
    assert err.splitlines()[0].startswith("note: compile=true: torch.compile of the ppo loss")
    assert main([*args, "compile=false", "progress=true", f"run_dir={tmp_path / 'e'}"]) == 0
    assert "torch.compile" not in capsys.readouterr().err  # eager: no note


def _help_keys(text: str) -> dict[str, str]:
    """``key -> default`` of the lines under "keys (" in a short help."""
    body = text.split("keys (key=default")[1].split("\n\n")[0].splitlines()[1:]
    out = {}
    for line in body:
        left, meaning = line.strip().split(None, 1)
        assert meaning.strip(), line  # every key has its one line of text
        key, _, default = left.partition("=")
        out[key] = default
    return out


def test_train_help_is_short_fast_and_true_to_the_recipe():
    """``firl train --help``: the keys a user sets, one line each with text, in under 2 s and
    without importing torch; each default is the composed recipe's (for the default recipe
    and for task=SlopedHopper-12); ``method=firl`` adds firl's own keys; ``--all`` is the
    full list."""
    import subprocess
    import sys

    from omegaconf import OmegaConf

    from firl_torchrl.cli import _SCHEMA_DEFAULTS, LOGGER_CHOICES, TRAIN_KEYS, _shown_value
    from firl_torchrl.recipes import compose
    from firl_torchrl.recipes.config import LOGGERS, TrainConfig

    assert tuple(LOGGER_CHOICES) == tuple(LOGGERS)
    schema = OmegaConf.structured(TrainConfig)
    for key, value in _SCHEMA_DEFAULTS.items():  # the fallbacks are the schema's defaults
        assert (
            OmegaConf.to_container(OmegaConf.create({"v": OmegaConf.select(schema, key)}))["v"]
            == value
        ), key
    code = (
        "import sys; from firl_torchrl.cli import main; rc = main(sys.argv[1:]); "
        "heavy = sorted(m for m in ('torch', 'torchrl', 'hydra') if m in sys.modules); "
        "print('HEAVY', heavy); sys.exit(rc)"
    )
    for overrides in ([], ["task=SlopedHopper-12"]):
        done = subprocess.run(
            [sys.executable, "-c", code, "train", *overrides, "--help"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        # fast because nothing heavy is imported (what makes it fast is checked, not a time)
        assert "HEAVY []" in done.stdout, done.stdout[-200:]
        lines = done.stdout.splitlines()
        assert len(lines) < 60, len(lines)
        shown = _help_keys(done.stdout)
        assert list(shown) == list(TRAIN_KEYS)
        cfg = OmegaConf.to_container(compose(overrides), resolve=True)
        for key, default in shown.items():
            value = cfg
            for part in key.split("."):
                value = value[part]
            assert default == _shown_value(value), (overrides, key, default, value)
    done = subprocess.run(
        [sys.executable, "-c", code, "train", "method=firl", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "method=firl's own keys" in done.stdout and "method.loss.alpha=" in done.stdout
    own = done.stdout.split("method=firl's own keys")[1].splitlines()[1:]
    assert own and all(len(line.split(None, 1)) == 2 for line in own), own
    assert "${" not in done.stdout


def test_each_methods_own_keys_have_their_meaning_and_firls_are_the_event_heads():
    """``firl train method=<m> --help``: every key a method recipe sets has its own line of text
    (METHOD_KEY_TEXT, not the see-the-recipe fallback); firl (the risk-premium learner) lists
    its premium critic and event head, firl_nested (the one-step nested learner) its atoms,
    kappa and critic target."""
    from firl_torchrl.cli import _choices, method_keys

    for method in _choices("method"):
        lines = method_keys(method)
        assert lines[0] == f"method={method}'s own keys (recipes/method/{method}.yaml):", lines
        assert not [ln for ln in lines[1:] if "see recipes/method" in ln], (method, lines)
    firl = "\n".join(method_keys("firl"))
    for needle in (
        "method.critic=premium",
        "method.event_head.net=separate",
        "method.event_head.fourier_features=64",
        "method.loss.event_weight=10.0",
        "method.target_polyak_steps=null",
    ):
        assert needle in firl, (needle, firl)
    assert "num_quantiles" not in firl and "kappa" not in firl and "critic_target" not in firl
    nested = "\n".join(method_keys("firl_nested"))
    for needle in (
        "method.critic=nested",
        "method.num_quantiles=16",
        "method.loss.kappa=0.0",
        "method.loss.critic_target=nested",
    ):
        assert needle in nested, (needle, nested)
    assert "event_head" not in nested


# ----------------------------------------------------------------------- low rows
def test_the_rounding_note_does_not_precede_an_unrelated_error(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["compare", "methods=[ppo,nope]", "seeds=[0]", "collector.total_frames=100"]
    assert main(args) == 2
    err = _one_line_error(capsys)  # the error alone: no "note: ... total_frames" line first
    assert "unknown method 'nope'" in err and "note" not in err
    assert list(tmp_path.iterdir()) == []


def test_the_interrupt_message_is_on_its_own_line(tmp_path, monkeypatch):
    """Ctrl-C with the bar on: the bar is closed (its line ended) before the message."""
    import contextlib
    import io

    calls = []
    real = train_module._update_epoch

    def interrupt_in_iteration_2(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(train_module, "_update_epoch", interrupt_in_iteration_2)
    both = io.StringIO()
    args = ["train", f"run_dir={tmp_path / 'run'}", *TINY, SHORT, "progress=true"]
    with contextlib.redirect_stdout(both), contextlib.redirect_stderr(both):
        assert main([*args, "collector.total_frames=320"]) == 130
    text = both.getvalue()
    at = text.index("interrupted after 1 iterations")
    assert at > 0 and text[at - 1] == "\n", repr(text[max(0, at - 80) : at + 40])


def test_the_docs_error_examples_are_what_the_command_prints(tmp_path, capsys, monkeypatch):
    """docs/cli.md's ``$ firl ...`` examples print exactly the line shown (its method list had
    lost quasimetric_ppo)."""
    import re
    import shlex
    from pathlib import Path

    monkeypatch.chdir(tmp_path)
    text = (Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text(encoding="utf-8")
    pairs = re.findall(r"^\$ (firl [^\n]*)\n([^\n$`][^\n]*)$", text, re.MULTILINE)
    assert len(pairs) >= 3, pairs
    for command, shown in pairs:
        assert main(shlex.split(command)[1:]) == 2, command
        assert _one_line_error(capsys) == shown, command


def test_the_layer_map_and_the_makefile_match_the_code():
    """docs/architecture.md names every module of these packages; the Makefile's demo comment
    says the demo's seed count."""
    from pathlib import Path

    from firl_torchrl.recipes import demo

    root = Path(__file__).resolve().parents[1]
    arch = (root / "docs" / "architecture.md").read_text(encoding="utf-8")
    for package in ("objectives", "risk", "exact", "recipes", "modules", "transforms", "geometry"):
        line = next(ln for ln in arch.splitlines() if f"{package}/{{" in ln)
        named = set(line.split("{")[1].split("}")[0].split(","))
        files = {p.stem for p in (root / "src" / "firl_torchrl" / package).glob("*.py")}
        missing = {f for f in files - named - {"__init__"} if f"{package}/{f}.py" not in arch}
        assert not missing, (package, sorted(missing))
    make = (root / "Makefile").read_text(encoding="utf-8")
    assert f"x {len(demo.SEEDS)} seeds" in make


def test_the_losses_default_to_the_pinball_critic_the_recipes_use():
    """``FiRLNestedLoss(kappa=...)`` defaulted to 1.0 (Huber), what docs/risk_measurements.md calls a measured
    pitfall of the nested target; the library default is now the recipes' 0."""
    from firl_torchrl.modules import make_categorical_actor, make_nested_cvar_critic
    from firl_torchrl.objectives import FiRLNestedLoss, QuantileCriticLoss
    from firl_torchrl.recipes.config import FiRLNestedLossConfig, QuantileCriticLossConfig

    critic = make_nested_cvar_critic(4, in_features=3)
    assert FiRLNestedLoss(make_categorical_actor(2, in_features=3), critic).kappa == 0.0
    assert QuantileCriticLoss(critic).kappa == 0.0
    assert FiRLNestedLossConfig().kappa == 0.0 and QuantileCriticLossConfig().kappa == 0.0


@pytest.mark.parametrize(
    "override, needles",
    [
        ("collector.num_workers=abc", ["collector.num_workers='abc'", "or auto"]),
        ("collector.num_workers=0", ["collector.num_workers=0", "positive integer"]),
        ("task.num_envs=0", ["task.num_envs=0", ">= 1"]),
        ("optim.lr=-1", ["optim.lr=-1.0", "> 0", "optim.lr=3e-4"]),
        ("task.gamma=1.5", ["task.gamma=1.5", "in (0, 1]"]),
        ("ppo.lmbda=2", ["ppo.lmbda=2.0", "in [0, 1]"]),
        ("optim.weight_decay=-1", ["optim.weight_decay=-1.0", ">= 0"]),
    ],
)
def test_bad_numbers_beyond_the_table_are_one_line_before_anything_is_written(
    tmp_path, capsys, monkeypatch, override, needles
):
    """Inputs the issue's table did not list (its acceptance run tries others): they used to
    end in a traceback (optim.lr=-1, collector.num_workers=abc) or leave a run folder with
    only config.yaml (collector.num_workers=0 with collector.sync=false)."""
    monkeypatch.chdir(tmp_path)
    args = ["train", "collector.sync=false", "max_iterations=1", *TINY, override]
    assert main(args) == 2
    err = _one_line_error(capsys)
    for needle in needles:
        assert needle in err, (needle, err)
    assert list(tmp_path.iterdir()) == []


def test_a_make_env_key_without_plus_says_how_to_add_it(capsys):
    assert main(["train", "task.env_kwargs.slope_deg=3"]) == 2
    err = _one_line_error(capsys)
    assert "+task.env_kwargs.slope_deg=..." in err and "'slope_deg'" in err, err


@pytest.mark.parametrize("key, value", [("run_dir", "/dev/null/run"), ("runs_root", "/dev/null/x")])
def test_an_unwritable_run_folder_is_one_line(capsys, key, value):
    assert main(["train", f"{key}={value}", "max_iterations=1", *TINY]) == 2
    err = _one_line_error(capsys)
    assert f"{key}={value}: cannot create the run folder" in err and "Not a directory" in err


def test_help_for_an_unknown_task_says_so():
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "firl_torchrl.cli", "train", "task=Nope", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0 and "note: task=Nope is not a task recipe here" in done.stdout


def test_the_full_help_cuts_no_section_text_mid_sentence(capsys):
    assert main(["train", "--help", "--all"]) == 0
    sections = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  [")]
    assert len(sections) >= 6
    for line in sections:
        text = line.split("]", 1)[1].strip()
        assert not text or text.endswith("."), line  # a whole sentence, or none
        assert "``" not in text and ":func:" not in text, line


@pytest.mark.parametrize("override", ["+foo=1", "+ppo.foo=1", "+method.foo=1", "+task.foo=1"])
def test_an_added_key_that_nothing_reads_is_one_line(tmp_path, capsys, monkeypatch, override):
    """``+ppo.foo=1`` used to train and ignore it; + still adds make_env overrides."""
    monkeypatch.chdir(tmp_path)
    assert main(["train", override, "max_iterations=1", *TINY]) == 2
    err = _one_line_error(capsys)
    assert "nothing reads" in err and "task.env_kwargs" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "overrides, needles",
    [
        (["collector=ray"], ["collector.backend=ray needs ray", "collector=single"]),
        (["collector.backend=nope"], ["collector.backend='nope'", "direct, process, ray"]),
    ],
)
def test_the_collector_backend_is_checked_before_anything_is_written(
    tmp_path, capsys, monkeypatch, overrides, needles
):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(train_module, "_importable", lambda module: module != "ray")
    assert main(["train", *overrides, "max_iterations=1", *TINY]) == 2
    err = _one_line_error(capsys)
    for needle in needles:
        assert needle in err, (needle, err)
    assert list(tmp_path.iterdir()) == []  # it used to leave a run folder with config.yaml


def test_a_task_without_its_optional_package_is_one_line(tmp_path, capsys, monkeypatch):
    from firl_torchrl.envs import spot

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(spot, "spot_model_dir", lambda: None)
    assert main(["train", "task=SpotRamp", "max_iterations=1", *TINY]) == 2
    err = _one_line_error(capsys)
    assert "task.id=SpotRamp" in err and "quadruped" in err, err
    assert list(tmp_path.iterdir()) == []


def test_dir_of_the_package_lists_its_lazy_names_without_loading_them():
    import subprocess
    import sys

    code = (
        "import sys, firl_torchrl as f; names = dir(f); "
        "print(sorted(names)); print('torch' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    names, loaded = done.stdout.splitlines()
    for name in ("FinslerTransform", "MujocoKinematics", "objectives", "risk", "__version__"):
        assert repr(name) in names, names
    assert "'importlib'" not in names and "'annotations'" not in names and "'Any'" not in names
    assert loaded == "False"  # dir() loads nothing


@pytest.mark.parametrize("command", ["compare", "sweep-slope"])
def test_an_unwritable_out_folder_is_one_line_before_any_training(capsys, monkeypatch, command):
    import firl_torchrl.recipes.compare as compare_module

    def no_training(*args, **kwargs):
        raise AssertionError("the out= folder must be checked before training")

    monkeypatch.setattr(compare_module, "run_one", no_training)
    args = [command, "methods=[ppo]", "seeds=[0]", "out=/dev/null/x", "max_iterations=1", *TINY]
    assert main(args) == 2
    assert "out=/dev/null/x: cannot create the output folder" in _one_line_error(capsys)


def test_a_python_warning_in_a_command_is_one_line(capsys):
    import warnings

    import firl_torchrl.cli as cli

    saved = warnings.formatwarning
    try:
        cli._one_line_warnings(lambda: "compare")
        text = warnings.formatwarning("methods repeat\n a name", UserWarning, "x.py", 3)
    finally:
        warnings.formatwarning = saved
    assert text == "firl compare: warning: methods repeat a name\n"
