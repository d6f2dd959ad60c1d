"""The ``firl`` console command (``firl --help``, ``firl <command> --help``).

::

    firl [--import MODULE ...] <command> [key=value ...]

    firl train method=firl task=SlopedHopper-12 [hydra overrides ...]
    firl train resume=<run dir> [max_iterations=... ...]
    firl evaluate checkpoint=<run dir or checkpoint.pt> [episodes=100 seeds=[0] deterministic=true]
    firl compare task=DirectionalTerrain methods=[ppo,firl] seeds=[0,1,2] [out=...] [overrides]
    firl sweep-slope methods=[ppo,firl] slopes=[0,3,6,9,12] seeds=[0] [overrides]
    firl list

Overrides are hydra's ``key=value`` (``firl train --help`` lists the keys a user sets, one line
each, ``method=<m> --help`` adds the method's own, ``--help --all`` every key with its default);
a misspelt method, task or key, or a bad value, fails before anything is built with one line
naming it, and exit status 2. ``--import MODULE`` imports a module that adds tasks with
:func:`firl_torchrl.envs.register_task` (installed packages can instead declare an entry point
in the group ``firl_torchrl.tasks``); a run records the modules in its ``config.yaml``
(``imports``), so ``firl evaluate`` and ``resume=`` of that run import them again.

Nothing here imports torch or TorchRL at module level: ``firl --help`` prints at once.
"""

from __future__ import annotations

import importlib
import os
import sys
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["COMMANDS", "UsageError", "main"]

#: exit status of a usage error (bad command, key or value), as shells and argparse use
EXIT_USAGE = 2
#: exit status after Ctrl-C (128 + SIGINT), once the checkpoint is written
EXIT_INTERRUPTED = 130


class UsageError(ValueError):
    """A bad command line: one line naming the argument, the value and the fix (exit 2)."""


@dataclass(frozen=True)
class Command:
    """One ``firl`` command: its runner, usage lines, own keys and whether it takes overrides."""

    run: Callable[[Sequence[str]], int]
    summary: str
    usage: tuple[str, ...]
    #: ``key -> (default as written, meaning)`` of the command's own arguments
    keys: dict[str, tuple[str, str]]
    #: it also takes every ``firl train`` key (hydra overrides of the recipe)
    overrides: bool = False


# ------------------------------------------------------------------------- argument parsing
def _parse_value(key: str, raw: str) -> Any:
    """A command-line value as hydra reads it (``[0,1]`` a list, ``3`` an int, ``true`` a bool)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        return OverridesParser.create().parse_override(f"{key}={raw}").value()
    except HydraException:
        return raw


def _split(
    args: Sequence[str], own: Sequence[str], command: str
) -> tuple[dict[str, Any], dict[str, str], list[str]]:
    """Split ``key=value`` args into this command's own keys (parsed), their raw text, and the rest."""
    mine: dict[str, Any] = {}
    raw: dict[str, str] = {}
    rest: list[str] = []
    for arg in args:
        key, sep, value = arg.partition("=")
        if not sep:
            raise UsageError(
                f"expected key=value, got {arg!r}; see `firl {command} --help` for the keys."
            )
        if key in own:
            mine[key], raw[key] = _parse_value(key, value), value
        else:
            rest.append(arg)
    return mine, raw, rest


def positive_int(key: str, value: Any, raw: str | None = None) -> int:
    """``value`` as an int >= 1, or a :class:`UsageError` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        shown = raw if raw is not None else value
        raise UsageError(f"{key}={shown} must be a positive integer (>= 1), e.g. {key}=100.")
    return value


def int_list(key: str, value: Any, raw: str | None = None) -> list[int]:
    """``value`` (one int or a list of ints) as a non-empty list of ints, or a :class:`UsageError`."""
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    shown = raw if raw is not None else value
    if not values:
        raise UsageError(f"{key}={shown} is empty; name at least one, e.g. {key}=[0,1,2].")
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        raise UsageError(
            f"{key}={shown} must be a non-empty list of integers (seeds are whole numbers), "
            f"e.g. {key}=[0,1,2]."
        )
    return values


def float_list(key: str, value: Any, raw: str | None = None) -> list[float]:
    """``value`` (one number or a list) as a non-empty list of floats, or a :class:`UsageError`."""
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    shown = raw if raw is not None else value
    if not values:
        raise UsageError(f"{key}={shown} is empty; name at least one, e.g. {key}=[0,6,12].")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise UsageError(f"{key}={shown} must be a non-empty list of numbers, e.g. {key}=[0,6,12].")
    return [float(v) for v in values]


def str_list(key: str, value: Any, raw: str | None = None) -> list[str]:
    """``value`` (one name or a list of names) as a list of strings."""
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    return [str(v) for v in values]


def parse_deterministic(value: Any, raw: str | None = None) -> bool | str:
    """``deterministic=``: any boolean spelling OmegaConf accepts (``true``/``false``,
    ``yes``/``no``, ``on``/``off``, ``1``/``0``, any case) or ``both``."""
    from omegaconf.errors import ValidationError
    from omegaconf.nodes import BooleanNode

    if isinstance(value, str) and value.strip().lower() == "both":
        return "both"
    try:
        return bool(BooleanNode().validate_and_convert(value))
    except (ValidationError, ValueError):
        shown = raw if raw is not None else value
        raise UsageError(
            f"deterministic={shown} must be true (the mean action), false (sampled actions) "
            "or both."
        ) from None


def _check_seed_overrides(overrides: Sequence[str]) -> None:
    """``seed=abc``: say what a seed is before hydra's type error does."""
    for ov in overrides:
        key, _, value = ov.partition("=")
        if key.lstrip("+~") == "seed":
            parsed = _parse_value("seed", value)
            if isinstance(parsed, bool) or not isinstance(parsed, int):
                raise UsageError(
                    f"seed={value} must be an integer (a seed is a whole number that fixes the "
                    "random draws), e.g. seed=0."
                )


# ------------------------------------------------------------------------- plugin modules
def import_modules(modules: Sequence[str]) -> None:
    """Import each module of ``--import`` / a run's ``imports`` (they register their tasks)."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise UsageError(
                f"--import {name}: {err}; the module must be importable here (on PYTHONPATH or "
                "installed)."
            ) from None


def _run_folder(path: str | Path) -> Path:
    p = Path(path)
    return p.parent if p.is_file() else p


def _recorded_imports(run: str | Path) -> list[str]:
    """The ``imports`` a run folder's ``config.yaml`` records (none when it has no config)."""
    from omegaconf import OmegaConf

    path = _run_folder(run) / "config.yaml"
    if not path.is_file():
        return []
    try:
        cfg = OmegaConf.load(path)
    except Exception:  # an unreadable config is reported by the loader that needs it
        return []
    return [str(m) for m in (cfg.get("imports") or [])]


def _task_imports(task_id: str, imports: Sequence[str]) -> list[str]:
    """``imports`` plus the module that registered ``task_id`` when it is not built in and can
    be imported again in a new process (not ``__main__``)."""
    from firl_torchrl.envs import task_info

    try:
        module = task_info(task_id).get("module")
    except ValueError:
        module = None
    out = list(imports)
    if module and not module.startswith("firl_torchrl.") and module != "__main__":
        if module not in out:
            out.append(module)
    return out


# ------------------------------------------------------------------------- commands
def load_resume_config(run_dir: str, overrides: Sequence[str]):
    """The saved config of ``run_dir`` with ``overrides`` applied (keys must exist)."""
    from omegaconf import OmegaConf

    from firl_torchrl.recipes.checkpoint import load_resume_checkpoint
    from firl_torchrl.recipes.config import RecipeError

    path = Path(run_dir) / "config.yaml"
    load_resume_checkpoint(run_dir)  # a missing or unreadable checkpoint fails here, first
    if not path.is_file():
        raise RecipeError(
            f"resume={run_dir}: the folder holds a checkpoint but no config.yaml; resume "
            "needs the run folder that firl train wrote."
        )
    cfg = OmegaConf.load(path)
    OmegaConf.set_struct(cfg, True)
    unknown = []
    for ov in overrides:
        key, _, value = ov.partition("=")
        if _same_resume_group(cfg, run_dir, key, value):
            continue  # the run's own method / task named again: nothing changes
        if OmegaConf.select(cfg, key, default="__missing__") == "__missing__":
            unknown.append(f"unknown override {key!r} for the resumed run {run_dir!r}.")
            continue
        OmegaConf.update(cfg, key, OmegaConf.create({"v": value})["v"], merge=False)
    if unknown:
        raise RecipeError(*unknown)
    cfg.resume = str(run_dir)
    return cfg


#: the recipe groups a resumed run keeps (its checkpoint holds that method's modules on that
#: task's specs): ``key -> where the run's choice is recorded in its config``
RESUME_FIXED = {
    "method": "method.name",
    "task": "task.id",
    "collector": None,
    "logger": None,
    # keys that change the checkpoint's modules or specs (their state would not load)
    "method.name": "method.name",
    "method.critic": "method.critic",
    "method.num_quantiles": "method.num_quantiles",
    "method.event_head.net": "method.event_head.net",
    "method.event_head.fourier_features": "method.event_head.fourier_features",
    "method.event_head.num_cells": "method.event_head.num_cells",
    "method.loss.event_replay": "method.loss.event_replay",
    "task.id": "task.id",
    "hidden": "hidden",
}


def _same_resume_group(cfg: Any, run_dir: str, key: str, value: str) -> bool:
    """``resume=<run> method=<m>`` (or ``task=``, ``collector=``, ``logger=``): a resumed run
    keeps its method, task, collector and logger; naming the run's own choice again is
    accepted (``True``: skip that override), another one is a one-line error that says how to
    get what was meant; ``False`` for any other key."""
    from omegaconf import OmegaConf

    from firl_torchrl.recipes.config import RecipeError

    group = key.lstrip("+~")
    if group not in RESUME_FIXED:
        return False
    recorded = RESUME_FIXED[group]
    own = None if recorded is None else OmegaConf.select(cfg, recorded)
    if own is not None:
        own = OmegaConf.to_container(own) if OmegaConf.is_config(own) else own
        if str(own) == value or own == _parse_value(group, value):
            return True
    if group == "logger":  # the run's logger node, by its TorchRL class
        target = str(OmegaConf.select(cfg, "logger._target_", default="") or "")
        names = {"csv": "CSVLogger", "wandb": "WandbLogger", "tensorboard": "TensorboardLogger"}
        own = next((n for n, cls in names.items() if target.endswith(cls)), None)
        if own == value:
            return True
    what = f" {own!r}" if own is not None else ""
    keys = f" (its keys, e.g. {group}.<key>=..., can be changed)" if group in _GROUP_NAMES else ""
    raise RecipeError(
        f"resume={run_dir} continues the run with its own {group}{what}; {group}={value} "
        f"would need a new run: drop resume= (firl train {group}={value} ...), or drop "
        f"{group}= to continue this one{keys}."
    )


def finished_notice(cfg: Any) -> str | None:
    """One line when ``resume=`` names a run whose checkpoint already holds its whole budget
    (nothing would be trained): what it did and how to extend it; ``None`` otherwise."""
    from firl_torchrl.recipes.checkpoint import load_resume_checkpoint
    from firl_torchrl.recipes.speed import num_iterations

    if not cfg.get("resume"):
        return None
    ckpt = load_resume_checkpoint(cfg.resume)
    done, n_iters = int(ckpt["iteration"]), num_iterations(cfg)
    if done < n_iters:
        return None
    total, fpb = int(cfg.collector.total_frames), int(cfg.collector.frames_per_batch)
    capped = cfg.get("max_iterations") is not None and int(cfg.max_iterations) * fpb < total
    more = (
        f"max_iterations={done + 10}" if capped else f"collector.total_frames={(done + 10) * fpb}"
    )
    return (
        f"resume={cfg.resume}: the run is already finished ({done} iterations, "
        f"{int(ckpt['frames'])} frames); nothing to train. To train it further, raise "
        f"{more.split('=')[0]}, e.g. firl train resume={cfg.resume} {more}."
    )


def budget_notice(cfg: Any) -> str | None:
    """One line when ``collector.total_frames`` is not a whole number of batches: the run
    rounds up to whole batches (as TorchRL's collectors do) and says so.

    The recipe is checked first (:func:`~firl_torchrl.recipes.train.check_config`), so a bad
    count is its one-line error, not a note."""
    from firl_torchrl.recipes.train import check_config

    check_config(cfg)
    total, fpb = int(cfg.collector.total_frames), int(cfg.collector.frames_per_batch)
    if total % fpb == 0:
        return None
    batches = -(-total // fpb)
    capped = cfg.get("max_iterations")
    if capped is not None and int(capped) < batches:
        return None  # max_iterations decides the length
    return (
        f"note: collector.total_frames={total} is not a multiple of "
        f"collector.frames_per_batch={fpb}; training {batches * fpb} frames ({batches} batches)."
    )


def _notify(line: str | None) -> None:
    if line:
        print(line, file=sys.stderr)


def cmd_train(args: Sequence[str], imports: Sequence[str] = ()) -> int:
    mine, raw, rest = _split(args, ["resume"], "train")
    _check_seed_overrides(rest)
    from firl_torchrl.recipes import compose, train

    if mine.get("resume"):
        import_modules(_recorded_imports(raw["resume"]))
        cfg = load_resume_config(raw["resume"], rest)
    else:
        cfg = compose(rest)
        cfg.imports = _task_imports(cfg.task.id, [*cfg.get("imports", []), *imports])
    _notify(budget_notice(cfg))
    finished = finished_notice(cfg)
    if finished:
        print(finished)
        return 0
    result = train(cfg)
    last = result.history[-1] if result.history else {}
    print(
        f"run folder: {result.run_dir}  iterations: {result.iterations}  frames: {result.frames}"
        + (
            f"  CVaR_0.1 cost: {last['train/episode_cost_cvar0.1']:.3f}"
            if "train/episode_cost_cvar0.1" in last
            else ""
        )
    )
    return EXIT_INTERRUPTED if getattr(result, "interrupted", False) else 0


def cmd_evaluate(args: Sequence[str], imports: Sequence[str] = ()) -> int:
    own = list(COMMANDS["evaluate"].keys)
    mine, raw, rest = _split(args, own, "evaluate")
    if "checkpoint" not in mine:
        raise UsageError("give checkpoint=<run dir or checkpoint.pt>; see `firl evaluate --help`.")
    if rest:
        raise UsageError(
            f"unknown arguments {rest}; valid: {', '.join(own)} (see `firl evaluate --help`)."
        )
    episodes = positive_int("episodes", mine.get("episodes", 100), raw.get("episodes"))
    seeds = int_list("seeds", mine["seeds"], raw.get("seeds")) if "seeds" in mine else None
    deterministic = parse_deterministic(mine.get("deterministic", True), raw.get("deterministic"))
    video = str(raw.get("video") or mine.get("video") or "")
    if video and not video.endswith((".gif", ".png")):
        raise UsageError(
            f"video={video}: give a .gif (an animation of the episode) or a .png (a strip of "
            "frames; DirectionalTerrain: the trajectory figure)."
        )
    import_modules(_recorded_imports(raw["checkpoint"]))
    from firl_torchrl.recipes.compare import evaluate_checkpoint

    res = evaluate_checkpoint(
        raw["checkpoint"], episodes=episodes, seeds=seeds, deterministic=deterministic
    )
    if seeds is None:
        used = [int(s) for s in res["seed"].reshape(-1).tolist()]
        print(
            f"evaluation seeds: {used} (10000 + the run's training seed, as firl compare; "
            "seeds=[...] to choose)"
        )
    for mode in ("deterministic", "stochastic"):
        if mode in res.keys():
            sub = res[mode]
            print(
                f"{mode}: success {sub['success_rate'].mean():.3f}  fall {sub['fall_rate'].mean():.3f}  "
                f"energy {sub['energy'].mean():.3f} J  CVaR_0.1 cost {sub['cvar_cost'].mean():.3f}  "
                f"CVaR_0.1 impact {sub['cvar_impact'].mean():.3f}"
            )
    if video:
        from firl_torchrl.recipes.compare import record_video

        seed = None if seeds is None else seeds[0]
        print(f"video: {record_video(raw['checkpoint'], video, seed=seed)}")
    return 0


def _compare_args(command: str, args: Sequence[str]) -> tuple[dict[str, Any], list[str]]:
    """Parse and check every own argument of compare / sweep-slope before anything is built."""
    spec = COMMANDS[command]
    mine, raw, rest = _split(args, list(spec.keys), command)
    _check_seed_overrides(rest)
    out: dict[str, Any] = {
        "task": str(mine.get("task", spec.keys["task"][0])),
        "methods": str_list(
            "methods", mine.get("methods", _parse_value("m", spec.keys["methods"][0]))
        ),
        "seeds": int_list(
            "seeds", mine.get("seeds", _parse_value("s", spec.keys["seeds"][0])), raw.get("seeds")
        ),
        "episodes": positive_int("episodes", mine.get("episodes", 100), raw.get("episodes")),
        "jobs": positive_int("jobs", mine.get("jobs", 1), raw.get("jobs")),
        "out_dir": raw.get("out"),
    }
    if "slopes" in spec.keys:
        default = _parse_value("s", spec.keys["slopes"][0])
        out["slopes"] = float_list("slopes", mine.get("slopes", default), raw.get("slopes"))
    if "baseline" in spec.keys:
        out["baseline"] = str(mine.get("baseline", "ppo"))
    return out, rest


def _compare_notice(a: dict[str, Any], rest: Sequence[str]) -> None:
    """The frame-budget line, once for all runs (they share ``collector``)."""
    if not a["methods"]:
        return  # compare() says that methods=[] is empty
    from firl_torchrl.recipes import compose

    # every method's recipe first: a bad one is its one-line error, with no note before it
    cfgs = [compose([f"method={m}", f"task={a['task']}", *rest]) for m in a["methods"]]
    _notify(budget_notice(cfgs[0]))


def _with_imports(task: str, rest: list[str], imports: Sequence[str]) -> list[str]:
    """``rest`` plus ``imports=[...]`` when the task comes from a module (each run records it)."""
    modules = _task_imports(task, imports)
    if not modules or any(o.partition("=")[0] == "imports" for o in rest):
        return rest
    return [*rest, f"imports=[{','.join(modules)}]"]


def cmd_compare(args: Sequence[str], imports: Sequence[str] = ()) -> int:
    a, rest = _compare_args("compare", args)
    rest = _with_imports(a["task"], rest, imports)
    _compare_notice(a, rest)
    from firl_torchrl.recipes.compare import compare

    out = compare(overrides=rest, **a)
    print(out.markdown)
    print(f"\nwritten: {', '.join(str(p) for p in out.files)}")
    return 0


def cmd_demo(args: Sequence[str], imports: Sequence[str] = ()) -> int:
    """``firl demo``: the main job, ``firl compare`` with the demo's recipe
    (:func:`firl_torchrl.recipes.demo.compare_args`); ``firl demo publish [out=...]`` copies a
    finished demo's table and figures into the docs (:func:`~firl_torchrl.recipes.demo.publish`)."""
    import time

    from firl_torchrl.recipes import demo

    if args[:1] == ["publish"]:
        outs = [a.split("=", 1)[1] for a in args[1:] if a.startswith("out=")]
        for path in demo.publish(outs[-1] if outs else demo.OUT):
            print(f"updated {path}")
        return 0
    t0 = time.perf_counter()
    rc = cmd_compare(demo.compare_args(args), imports)
    print(f"demo wall time: {time.perf_counter() - t0:.0f} s")
    return rc


def cmd_sweep(args: Sequence[str], imports: Sequence[str] = ()) -> int:
    a, rest = _compare_args("sweep-slope", args)
    rest = _with_imports(a["task"], rest, imports)
    _compare_notice(a, rest)
    from firl_torchrl.recipes.sweep import sweep_slope

    out = sweep_slope(overrides=rest, **a)
    print(out.markdown)
    print(f"\nwritten: {', '.join(str(p) for p in out.files)}")
    return 0


def cmd_list(args: Sequence[str], imports: Sequence[str] = ()) -> int:
    if args:
        raise UsageError(f"takes no arguments, got {list(args)}.")
    from firl_torchrl.envs import list_tasks
    from firl_torchrl.recipes.config import group_options

    print("methods:", ", ".join(group_options("method")))
    print("task recipes:", ", ".join(group_options("task")))
    print("tasks available here:", ", ".join(list_tasks()))
    print("collectors:", ", ".join(group_options("collector")))
    print("loggers:", ", ".join(group_options("logger")))
    return 0


_COMPARE_KEYS = {
    "task": ("DirectionalTerrain", "the task (`firl list`)"),
    "methods": ("[ppo,ppo_finsler,dist_ppo,firl]", "the methods to train (`firl list`)"),
    "seeds": ("[0,1,2]", "training seeds; each run is evaluated on seed 10000 + seed"),
    "episodes": ("100", "evaluation episodes per run (>= 1)"),
    "out": ("results/compare-<task>", "the output folder"),
    "jobs": ("1", "runs trained at a time, in parallel processes (>= 1)"),
    "baseline": ("ppo", "the method the energy column is normalised to"),
}

COMMANDS: dict[str, Command] = {
    "train": Command(
        cmd_train,
        "train one method on one task; writes a run folder (config.yaml, checkpoint.pt, logs/)",
        (
            "firl train [method=<m>] [task=<t>] [key=value ...]",
            "firl train resume=<run dir> [key=value ...]",
        ),
        {"resume": ("", "a run folder of firl train: continue it from its last checkpoint")},
        overrides=True,
    ),
    "evaluate": Command(
        cmd_evaluate,
        "evaluate a saved run: success, fall, energy, CVaR_0.1 cost and impact",
        ("firl evaluate checkpoint=<run dir or checkpoint.pt> [key=value ...]",),
        {
            "checkpoint": ("(required)", "a run folder or its checkpoint.pt"),
            "episodes": ("100", "episodes per seed (>= 1)"),
            "seeds": (
                "[10000+seed]",
                "evaluation seeds; default: 10000 + the run's training seed, as compare",
            ),
            "deterministic": (
                "true",
                "true: the mean action; false: sampled actions; both: one result each",
            ),
            "video": (
                "",
                "also write the first deterministic episode: <file>.gif (MuJoCo, Spot), "
                "<file>.png (a strip of frames; DirectionalTerrain: the trajectory figure)",
            ),
        },
    ),
    "compare": Command(
        cmd_compare,
        "train and evaluate methods x seeds on one task; table (CSV, Markdown) and figures",
        ("firl compare [task=<t>] [methods=[...]] [seeds=[...]] [key=value ...]",),
        dict(_COMPARE_KEYS),
        overrides=True,
    ),
    "demo": Command(
        cmd_demo,
        "the main job (make demo): compare on DirectionalTerrain, 5 methods x 5 seeds",
        ("firl demo [out=<folder>] [key=value ...]", "firl demo publish [out=results/demo]"),
        {
            "out": ("results/demo", "the output folder"),
            "publish": ("", "copy a finished demo's table and figures into README.md and docs/"),
        },
        overrides=True,
    ),
    "sweep-slope": Command(
        cmd_sweep,
        "compare at several slope angles; success and CVaR_0.1 against slope",
        ("firl sweep-slope [methods=[...]] [slopes=[...]] [seeds=[...]] [key=value ...]",),
        {
            **{k: v for k, v in _COMPARE_KEYS.items() if k != "baseline"},
            "methods": ("[ppo,firl]", "the methods to train (`firl list`)"),
            "seeds": ("[0]", "training seeds"),
            "slopes": ("[0,3,6,9,12]", "slope angles in degrees (task.env_kwargs.slope_deg)"),
            "out": ("results/sweep-slope-<task>", "the output folder"),
        },
        overrides=True,
    ),
    "list": Command(
        cmd_list,
        "the methods, task recipes, tasks, collectors and loggers available here",
        ("firl list",),
        {},
    ),
}


# ------------------------------------------------------------------------- help
def usage() -> str:
    """``firl --help``: the commands and the global option (no torch import)."""
    lines = [
        "usage: firl [--import MODULE ...] <command> [key=value ...]",
        "",
        "FiRL (Finsler cost + nested CVaR) training and evaluation for TorchRL.",
        "",
        "commands:",
    ]
    width = max(len(n) for n in COMMANDS)
    lines += [f"  {name:<{width}}  {cmd.summary}" for name, cmd in COMMANDS.items()]
    lines += [
        "",
        "options:",
        "  --import MODULE  import MODULE first (a module that calls register_task); the run",
        "                   records it, so a later evaluate or resume= imports it again",
        "  -h, --help       this message; `firl <command> --help` lists a command's keys",
        "                   (`--help --all`: every recipe key)",
        "",
        "examples:",
        "  firl train method=firl collector.total_frames=20480   # 10 batches (the default: 1M frames)",
        "  firl evaluate checkpoint=runs/<run dir> deterministic=both",
        "  firl compare methods=[ppo,firl] seeds=[0,1,2] collector.total_frames=20480",
    ]
    return "\n".join(lines)


def _flatten(node: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """``{"a": {"b": 1}}`` -> ``[("a.b", 1)]`` (an empty dict stays one key)."""
    out = []
    for key, value in node.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out += _flatten(value, name + ".")
        else:
            out.append((name, value))
    return out


def _first_sentence(doc: str) -> str:
    """A docstring's first sentence on one line, without reST markup (never cut mid-sentence).

    Examples:
        >>> _first_sentence("TorchRL collection: ``Collector`` (``num_workers=1``). More.")
        'TorchRL collection: Collector (num_workers=1).'
    """
    import re

    text = " ".join(doc.split())
    text = re.sub(r":\w+:`~?([^`]+)`", lambda m: m.group(1).split(".")[-1], text)
    text = text.replace("``", "")
    end = re.search(r"\.(\s|$)", text)
    return text[: end.start() + 1] if end else text


def _recipe_keys(overrides: Sequence[str]) -> list[str]:
    """Every key of the composed recipe (``overrides`` applied) with its default, by section."""
    from omegaconf import OmegaConf

    from firl_torchrl.recipes import compose
    from firl_torchrl.recipes.config import TrainConfig, group_options

    cfg = compose(list(overrides))
    lines = [
        "recipe groups (choose with group=<name>):",
        *(
            f"  {g}: {', '.join(group_options(g))}"
            for g in ("method", "task", "collector", "logger")
        ),
        "",
        "recipe keys (key=value; the schema is firl_torchrl.recipes.config.TrainConfig, the "
        "defaults recipes/config.yaml and its groups; `+key=value` adds a key, e.g. "
        "+task.env_kwargs.horizon=100):",
    ]
    sections = {f.name: f for f in TrainConfig.__dataclass_fields__.values()}
    last = None
    for key, value in _flatten(OmegaConf.to_container(cfg, resolve=True)):
        section = key.split(".")[0]
        if section != last and "." in key:
            doc = getattr(sections.get(section, None), "default_factory", None)
            doc = _first_sentence(getattr(doc, "__doc__", "") or "")
            lines.append(f"  [{section}]" + (f"  {doc}" if doc else ""))
            last = section
        elif "." not in key:
            last = None
        shown = OmegaConf.to_yaml({"v": value}).strip()[3:].replace("\n", " ")
        lines.append(f"    {key}={shown}" if "." in key else f"  {key}={shown}")
    return lines


# ------------------------------------------------------------------------- short help
#: the recipes' YAML (read as text for the short help: no hydra, no torch)
CONF_DIR = Path(__file__).resolve().parent / "recipes" / "conf"
#: the logger choices (TorchRL's ConfigStore nodes; firl_torchrl.recipes.config.LOGGERS)
LOGGER_CHOICES = ("csv", "wandb", "tensorboard")

#: the keys a user sets, in the order ``firl train --help`` shows them: ``key -> meaning``
#: (the defaults are read from the recipe YAML; ``--all`` lists every key of the schema)
TRAIN_KEYS: dict[str, str] = {
    "seed": "training seed: env resets, network initialisation, action sampling",
    "collector.total_frames": "training budget in env frames (rounded up to whole batches)",
    "max_iterations": "stop after this many iterations (null: the budget decides)",
    "collector.frames_per_batch": "frames per iteration, task.num_envs x steps per env",
    "task.num_envs": "envs stepped together as one batched env",
    "task.gamma": "discount per env step of every method (ppo.gamma follows it)",
    "task.cost_coef": "Finsler shaping: reward = task reward - cost_coef x F",
    "task.env_kwargs": "the task's make_env overrides: +task.env_kwargs.horizon=100 adds one",
    "task.train_env_kwargs": "make_env overrides of the training envs only (evaluation: none)",
    "task.obs_norm": "normalise the observation (VecNormV2; the MuJoCo tasks' recipes)",
    "task.firl.entropy_coeff": "firl's entropy bonus on this task (MuJoCo 0, DirectionalTerrain 0.03)",
    "ppo.epochs": "passes over each batch",
    "ppo.mini_batch_size": "frames per gradient step (divides collector.frames_per_batch)",
    "ppo.lmbda": "GAE lambda",
    "ppo.clip_epsilon": "PPO clip range of the probability ratio",
    "ppo.entropy_coeff": "entropy bonus (a method may set its own: method.loss.entropy_coeff)",
    "ppo.entropy_final": "anneal the entropy bonus linearly to this (null: constant)",
    "ppo.entropy_anneal_frac": "share of the iterations the entropy anneal takes, then held",
    "optim.lr": "Adam learning rate",
    "optim.anneal_lr": "decay the learning rate linearly to 0 over the run",
    "hidden": "hidden layer widths of the actor and critic MLPs",
    "device": "cpu, cuda or mps (checked before anything is built)",
    "torch_threads": "torch threads of the learner",
    "compile": "torch.compile the loss: true, false or auto (MuJoCo runs of >= 20 iterations)",
    "collector.sync": "true: collect, then update (exact); false: overlapped; auto",
    "collector.num_workers": "worker processes of the overlapped collection (auto: the cores)",
    "checkpoint.every": "iterations between checkpoints (resume= continues from the last)",
    "run_dir": "the run folder (null: <runs_root>/<method>-<task>-seed<seed>-<time>)",
    "runs_root": "where run folders are made",
    "progress": "the progress bar",
}
#: the schema's defaults of the keys the YAML does not set (TrainConfig's)
_SCHEMA_DEFAULTS = {
    "max_iterations": None,
    "hidden": [64, 64],
    "run_dir": None,
    "runs_root": "runs",
    "progress": True,
    "optim.anneal_lr": False,
    "task.num_envs": 64,
    "task.gamma": 0.99,
    "task.cost_coef": 0.02,
    "task.env_kwargs": {},
    "task.train_env_kwargs": {},
    "task.obs_norm": False,
    "task.firl.entropy_coeff": 0.0,
    "collector.frames_per_batch": 2048,
    "collector.total_frames": 1_000_000,
    "collector.num_workers": 1,
    "collector.sync": "auto",
}
#: one line per method key the method recipes set (``method.<key>``)
METHOD_KEY_TEXT: dict[str, str] = {
    "name": "the method's name (set by method=<m>)",
    "critic": "the critic: scalar, premium, nested, nested_q, quantile or quasimetric",
    "num_quantiles": "atoms of the distributional critic",
    "target_polyak": "Polyak factor of the target critic (with method.loss.delay_value)",
    "target_polyak_steps": "steps per iteration at which target_polyak is stated (null: per step)",
    "episode_return": "the training env also sums the episode return (CPPO's constraint)",
    "finsler": "the Finsler shaping of the reward (null: task reward only)",
    "finsler.w_drift": "weight of the uphill drift term of F",
    "finsler.w_friction": "weight of the lateral friction term of F",
    "loss.alpha": "CVaR level in (0, 1]: the worst alpha fraction of outcomes",
    "loss.kappa": "quantile-Huber threshold of the critic (0: the pinball loss)",
    "loss.critic_target": "nested (one-step CVaR targets) or return (the return distribution)",
    "loss.entropy_coeff": "entropy bonus of this method (instead of ppo.entropy_coeff)",
    "loss.delay_value": "bootstrap from a Polyak target critic (method.target_polyak)",
    "loss.loss_type": "TorchRL's PPO loss variant (clip)",
    "loss.functional": "TorchRL's functional call of the networks (false: direct, faster)",
    "loss.loss_critic_type": "critic regression loss (l2, smooth_l1)",
    "loss.threshold": "CPPO: lower bound on CVaR_alpha of the episode return",
    "loss.premium_coeff": "weight of the event head's loss (loss_premium)",
    "loss.event_weight": "weight (>= 1, prior-corrected) of the rare events in the head's BCE",
    "loss.event_replay": "event memory for the head's classifier, in transitions (0: none)",
    "loss.event_replay_batch": "pairs drawn from the event memory per minibatch",
    "event_head.net": "firl's event head: separate (its own classifier) or shared",
    "event_head.fourier_features": "random Fourier features of the observation for the head",
    "event_head.fourier_scale": "their frequency scale, per unit of observation",
    "event_head.num_cells": "the classifier's hidden sizes (null: the critic's)",
    "event_head.activation": "the classifier's activation (null: the critic's)",
    "event_head.logit_init": "the event logit's initial bias: prior p = sigmoid(logit_init)",
    "value.premium_params": "kappa from the online head or the target critic's (target)",
    "quasimetric.components": "IQE critic: components",
    "quasimetric.dim_per_component": "IQE critic: dimensions per component",
    "quasimetric.sym_dim": "IQE critic: symmetric embedding dimensions",
    "quasimetric.offset_scale": "IQE critic: scale of the goal offset",
}


def _yaml(path: Path) -> dict:
    import yaml

    return yaml.safe_load(path.read_text(encoding="utf-8")) or {}


def _choices(group: str) -> list[str]:
    if group == "logger":
        return list(LOGGER_CHOICES)
    root = CONF_DIR / group
    names = (p.relative_to(root).with_suffix("") for p in root.rglob("*.yaml"))
    return sorted(str(n) for n in names if not any(part.startswith("_") for part in n.parts))


def _group_choice(overrides: Sequence[str], group: str, default: str) -> str:
    for ov in overrides:
        key, _, value = ov.partition("=")
        if key == group:
            return value
    return default


def _dig(node: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return KeyError
        node = node[part]
    return node


def _shown_value(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, dict)):
        import json

        return json.dumps(value, separators=(",", ":")).replace('"', "")
    return str(value)


def short_recipe_keys(overrides: Sequence[str] = (), train: bool = True) -> list[str]:
    """The short ``firl train --help``: the groups and the keys a user sets, each on one line
    with its default and meaning (the recipe YAML read as text: no hydra, torch or TorchRL
    import), then the method's own keys when ``method=<m>`` is given."""
    root = _yaml(CONF_DIR / "config.yaml")
    defaults = {}
    for entry in root.get("defaults", []):
        if isinstance(entry, dict):
            defaults.update(entry)
    chosen = {g: _group_choice(overrides, g, str(defaults.get(g, ""))) for g in _GROUP_NAMES}
    sections = {"task": chosen["task"], "collector": chosen["collector"]}
    loaded = {}
    for group, choice in sections.items():
        path = CONF_DIR / group / f"{choice}.yaml"
        loaded[group] = _yaml(path) if path.is_file() else {}
    lines = []
    for g in _GROUP_NAMES:
        if chosen[g] not in _choices(g):
            lines.append(
                f"note: {g}={chosen[g]} is not a {g} recipe here (the keys below are the "
                f"defaults'); `firl list` names the choices."
            )
    lines += ["recipe groups (group=<name>):"]
    for g in _GROUP_NAMES if train else _GROUP_NAMES[1:]:  # compare: methods= picks them
        extra = ["(or any id of `firl list` as task.id=<id>)"] if g == "task" else []
        text = textwrap.wrap(" ".join([", ".join(_choices(g)), *extra]), 64)
        lines.append(_key_line(f"{g}={chosen[g]}", text[0]))
        lines += [" " * 36 + more for more in text[1:]]
    lines += ["", "keys (key=default  meaning; `firl train --help --all`: every key):"]
    for key, meaning in TRAIN_KEYS.items():
        section, _, rest = key.partition(".")
        value = _dig(loaded[section], rest) if section in loaded else KeyError
        if value is KeyError:
            value = _dig(root, key)
        if value is KeyError:
            value = _SCHEMA_DEFAULTS.get(key)
        lines.append(_key_line(f"{key}={_shown_value(value)}", meaning))
    method = _group_choice(overrides, "method", "")
    if not train:
        pass
    elif method:
        lines += [""] + method_keys(method)
    else:
        lines += ["", "a method's own keys: firl train method=<m> --help"]
    return lines


def _key_line(left: str, meaning: str, width: int = 36) -> str:
    if len(left) + 2 > width:
        return f"  {left}  {meaning}"
    return f"  {left:<{width - 2}}{meaning}"


def method_keys(method: str) -> list[str]:
    """``firl train method=<m> --help``: the keys recipes/method/<m>.yaml sets, one line each
    (keys that follow another key, ``${...}``, are left out: set the key they follow)."""
    path = CONF_DIR / "method" / f"{method}.yaml"
    if not path.is_file():
        return [f"method={method}: no such method; methods: {', '.join(_choices('method'))}"]
    node = _yaml(path)
    lines = [f"method={method}'s own keys (recipes/method/{method}.yaml):"]
    for key, value in _flat(node):
        if key == "defaults" or (isinstance(value, str) and value.startswith("${")):
            continue
        text = METHOD_KEY_TEXT.get(key, f"see recipes/method/{method}.yaml")
        lines.append(_key_line(f"method.{key}={_shown_value(value)}", text, width=40))
    return lines


def _flat(node: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for key, value in node.items():
        if isinstance(value, dict) and value:
            out += _flat(value, f"{prefix}{key}.")
        else:
            out.append((f"{prefix}{key}", value))
    return out


_GROUP_NAMES = ("method", "task", "collector", "logger")


def command_help(name: str, overrides: Sequence[str] = (), full: bool = False) -> str:
    """``firl <command> --help``: usage, the command's own keys, and the recipe's keys when it
    takes overrides: the keys a user sets, one line each (``method=<m>``: that method's own
    keys too), or with ``full`` (``--all``) every key of the composed recipe."""
    cmd = COMMANDS[name]
    lines = [f"usage: {u}" for u in cmd.usage] + ["", cmd.summary + "."]
    if cmd.keys:
        lines += ["", "arguments:"]
        width = max(len(k) for k in cmd.keys)
        lines += [
            f"  {k}={d:<{max(1, 28 - len(k))}} {meaning}" if d else f"  {k:<{width}}  {meaning}"
            for k, (d, meaning) in cmd.keys.items()
        ]
    if cmd.overrides:
        if name != "train":
            lines += [
                "",
                "every run of it takes the firl train keys below (methods= picks the method)",
            ]
        short = short_recipe_keys(overrides, train=name == "train")
        lines += [""] + (_recipe_keys(overrides) if full else short)
    return "\n".join(lines)


# ------------------------------------------------------------------------- entry point
def _global_options(argv: list[str]) -> tuple[list[str], list[str]]:
    """Take ``--import MODULE`` / ``--import=MODULE`` (anywhere) out of ``argv``."""
    imports, rest = [], []
    it = iter(argv)
    for arg in it:
        if arg == "--import":
            name = next(it, None)
            if not name or name.startswith("-") or "=" in name:
                raise UsageError("--import needs a module name, e.g. --import mypkg.tasks.")
            imports.append(name)
        elif arg.startswith("--import="):
            imports.append(arg.split("=", 1)[1])
        else:
            rest.append(arg)
    return imports, rest


def _one_line_warnings(command: Callable[[], str]) -> None:
    """Python warnings printed by the command as one line each (``firl <command>: warning:
    ...``), not the file, line and source line the default format adds."""
    import warnings

    def formatwarning(message, category, filename, lineno, line=None) -> str:
        name = command()
        return f"firl{' ' + name if name else ''}: warning: {' '.join(str(message).split())}\n"

    warnings.formatwarning = formatwarning


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``firl`` console script (exit 0, 2 for a usage error, 130 on Ctrl-C)."""
    import warnings

    saved = warnings.formatwarning  # one-line warnings while the command runs (then restored)
    try:
        return _main(argv)
    finally:
        warnings.formatwarning = saved


def _main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # TorchRL logs INFO lines (in colour) from inside the run, e.g. when the replay buffer's
    # storage is first filled, which land inside the progress bar: its own knob, read at its
    # import (and inherited by compare's worker processes); set it yourself to see them
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    name = ""
    _one_line_warnings(lambda: name)
    try:
        imports, argv = _global_options(argv)
        if argv[:1] == ["help"] and len(argv) > 1:
            argv = [argv[1], "--help"]
        if not argv or argv[0] in ("-h", "--help", "help"):
            print(usage())
            return 0
        name = argv[0]
        cmd = COMMANDS.get(name)
        if cmd is None:
            raise UsageError(
                f"unknown command {name!r}; commands: {', '.join(COMMANDS)} (see `firl --help`)."
            )
        args = argv[1:]
        if any(a in ("-h", "--help") for a in args):
            full = "--all" in args
            if full:
                import_modules(imports)
            given = [a for a in args if "=" in a and cmd.overrides]
            print(command_help(name, given, full=full))
            return 0
        import_modules(imports)
        if imports:  # compare's worker processes (spawn) load them too (envs.registry)
            from firl_torchrl.envs.registry import IMPORTS_ENV

            known = [m for m in os.environ.get(IMPORTS_ENV, "").split(",") if m]
            os.environ[IMPORTS_ENV] = ",".join(dict.fromkeys([*known, *imports]))
        return cmd.run(args, imports)
    except KeyboardInterrupt:
        print(f"firl {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (UsageError, FileNotFoundError) as err:
        return _usage_error(name, err)
    except ValueError as err:
        from firl_torchrl.recipes.config import RecipeError

        if isinstance(err, RecipeError):  # a bad recipe, override or value: before any training
            return _usage_error(name, err)
        raise


def _usage_error(name: str, err: BaseException) -> int:
    """One line per bad input (a :class:`RecipeError` with several ``lines``: one each)."""
    prefix = f"firl {name}: " if name else "firl: "
    for line in getattr(err, "lines", None) or (str(err),):
        print(prefix + _one_line(line), file=sys.stderr)
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
