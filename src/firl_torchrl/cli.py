"""The ``firl`` console command.

::

    firl train method=firl task=SlopedHopper-12 [hydra overrides ...]
    firl train resume=<run dir> [max_iterations=... ...]
    firl evaluate checkpoint=<run dir or checkpoint.pt> [episodes=100 seeds=[0]]
    firl compare task=DirectionalTerrain methods=[ppo,firl] seeds=[0,1,2] [out=...] [overrides]
    firl sweep-slope methods=[ppo,firl] slopes=[0,3,6,9,12] seeds=[0] [overrides]
    firl list

Overrides are hydra's ``key=value`` (see ``recipes/config.yaml``); a misspelt method, task or
key fails before anything is built, naming the valid choices.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

USAGE = __doc__


def _split(args: Sequence[str], own: Sequence[str]) -> tuple[dict[str, Any], list[str]]:
    """Split ``key=value`` args into this command's own keys (YAML-parsed) and overrides."""
    from omegaconf import OmegaConf

    mine: dict[str, Any] = {}
    rest: list[str] = []
    for arg in args:
        key, sep, value = arg.partition("=")
        if not sep:
            raise SystemExit(f"firl: expected key=value, got {arg!r}\n\n{USAGE}")
        if key in own:
            mine[key] = OmegaConf.to_container(OmegaConf.create({"v": value}))["v"]
            if isinstance(mine[key], str) and value.startswith("["):
                mine[key] = [v.strip() for v in value.strip("[]").split(",") if v.strip()]
        else:
            rest.append(arg)
    return mine, rest


def _as_list(value: Any) -> list:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def load_resume_config(run_dir: str, overrides: Sequence[str]):
    """The saved config of ``run_dir`` with ``overrides`` applied (keys must exist)."""
    from omegaconf import OmegaConf

    from firl_torchrl.recipes.config import RecipeError
    from firl_torchrl.recipes.graph import load_resume_checkpoint

    path = Path(run_dir) / "config.yaml"
    load_resume_checkpoint(run_dir)  # a missing or unreadable checkpoint fails here, first
    if not path.is_file():
        raise RecipeError(
            f"resume={run_dir}: the folder holds a checkpoint but no config.yaml; resume "
            "needs the run folder that firl train wrote."
        )
    cfg = OmegaConf.load(path)
    OmegaConf.set_struct(cfg, True)
    for ov in overrides:
        key, _, value = ov.partition("=")
        if OmegaConf.select(cfg, key, default="__missing__") == "__missing__":
            raise RecipeError(f"unknown override {key!r} for the resumed run {run_dir!r}.")
        OmegaConf.update(cfg, key, OmegaConf.create({"v": value})["v"], merge=False)
    cfg.resume = str(run_dir)
    return cfg


def cmd_train(args: Sequence[str]) -> int:
    from firl_torchrl.recipes import compose, train

    mine, rest = _split(args, ["resume"])
    if mine.get("resume"):
        cfg = load_resume_config(mine["resume"], rest)
    else:
        cfg = compose(rest)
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
    return 0


def cmd_evaluate(args: Sequence[str]) -> int:
    from firl_torchrl.recipes.compare import evaluate_checkpoint

    mine, rest = _split(args, ["checkpoint", "episodes", "seeds", "deterministic"])
    if "checkpoint" not in mine:
        raise SystemExit("firl evaluate: give checkpoint=<run dir or checkpoint.pt>")
    if rest:
        raise SystemExit(
            f"firl evaluate: unknown arguments {rest}; valid: checkpoint, episodes, seeds, deterministic"
        )
    res = evaluate_checkpoint(
        mine["checkpoint"],
        episodes=int(mine.get("episodes", 100)),
        seeds=[int(s) for s in _as_list(mine.get("seeds", [0]))],
        deterministic=mine.get("deterministic", True),
    )
    for mode in ("deterministic", "stochastic"):
        if mode in res.keys():
            sub = res[mode]
            print(
                f"{mode}: success {sub['success_rate'].mean():.3f}  fall {sub['fall_rate'].mean():.3f}  "
                f"energy {sub['energy'].mean():.3f}  CVaR_0.1 cost {sub['cvar_cost'].mean():.3f}  "
                f"CVaR_0.1 impact {sub['cvar_impact'].mean():.3f}"
            )
    return 0


def cmd_compare(args: Sequence[str]) -> int:
    from firl_torchrl.recipes.compare import compare

    mine, rest = _split(args, ["task", "methods", "seeds", "episodes", "out", "jobs", "baseline"])
    out = compare(
        task=str(mine.get("task", "DirectionalTerrain")),
        methods=[
            str(m)
            for m in _as_list(mine.get("methods", ["ppo", "ppo_finsler", "dist_ppo", "firl"]))
        ],
        seeds=[int(s) for s in _as_list(mine.get("seeds", [0, 1, 2]))],
        episodes=int(mine.get("episodes", 100)),
        out_dir=mine.get("out"),
        overrides=rest,
        jobs=int(mine.get("jobs", 1)),
        baseline=str(mine.get("baseline", "ppo")),
    )
    print(out.markdown)
    print(f"\nwritten: {', '.join(str(p) for p in out.files)}")
    return 0


def cmd_sweep(args: Sequence[str]) -> int:
    from firl_torchrl.recipes.sweep import sweep_slope

    mine, rest = _split(args, ["task", "methods", "seeds", "slopes", "episodes", "out", "jobs"])
    out = sweep_slope(
        task=str(mine.get("task", "DirectionalTerrain")),
        methods=[str(m) for m in _as_list(mine.get("methods", ["ppo", "firl"]))],
        slopes=[float(s) for s in _as_list(mine.get("slopes", [0, 3, 6, 9, 12]))],
        seeds=[int(s) for s in _as_list(mine.get("seeds", [0]))],
        episodes=int(mine.get("episodes", 100)),
        out_dir=mine.get("out"),
        overrides=rest,
        jobs=int(mine.get("jobs", 1)),
    )
    print(out.markdown)
    print(f"\nwritten: {', '.join(str(p) for p in out.files)}")
    return 0


def cmd_list(args: Sequence[str]) -> int:
    from firl_torchrl.envs import list_tasks
    from firl_torchrl.recipes.config import group_options

    print("methods:", ", ".join(group_options("method")))
    print("task recipes:", ", ".join(group_options("task")))
    print("tasks available here:", ", ".join(list_tasks()))
    print("collectors:", ", ".join(group_options("collector")))
    print("loggers:", ", ".join(group_options("logger")))
    return 0


COMMANDS = {
    "train": cmd_train,
    "evaluate": cmd_evaluate,
    "compare": cmd_compare,
    "sweep-slope": cmd_sweep,
    "list": cmd_list,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``firl`` console script."""
    from firl_torchrl.recipes.config import RecipeError

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE)
        return 0
    cmd = COMMANDS.get(argv[0])
    if cmd is None:
        print(f"firl: unknown command {argv[0]!r}; commands: {sorted(COMMANDS)}", file=sys.stderr)
        return 2
    try:
        return cmd(argv[1:])
    except (RecipeError, FileNotFoundError) as err:
        print(f"firl {argv[0]}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
