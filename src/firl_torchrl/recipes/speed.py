r"""The speed keys of a recipe and the compile checks.

``compile``, ``optim.fused``, ``collector.sync`` and ``collector.num_workers`` may be
``auto``: :func:`resolve_speed` replaces each by what the run uses (the fast path for a MuJoCo
task trained for at least :data:`AUTO_MIN_ITERATIONS` iterations, the exact path otherwise).
:func:`check_compile` says whether ``torch.compile`` can run here; :func:`compile_loss` and
:func:`loss_and_total` are one minibatch's loss, compiled or eager; :func:`compile_estimator`
compiles the value estimator's network part where it has one (firl's premium GAE).
"""

from __future__ import annotations

import copy
import os
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torch import nn

from firl_torchrl.recipes.config import RecipeError

__all__ = [
    "AUTO_MIN_ITERATIONS",
    "COMPILE_NOTE",
    "auto_workers",
    "check_compile",
    "compile_estimator",
    "compile_loss",
    "loss_and_total",
    "num_iterations",
    "resolve_speed",
    "total_loss",
]


#: ``auto`` takes the fast path for runs of at least this many iterations: the loss's compile
#: and a collector worker's start pay back within them (docs/bench_train_throughput.md)
AUTO_MIN_ITERATIONS = 20


def _cpu_count() -> int:
    """The cores this process may run on (``sched_getaffinity``, else ``os.cpu_count()``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def auto_workers(num_envs: int, cores: int, overlapped: bool) -> int:
    """``collector.num_workers=auto``: the largest divisor of ``num_envs`` not above the
    cores left for collection (``cores - 1`` when the learner runs beside the workers,
    else ``cores``), at least 1.

    Examples:
        >>> auto_workers(8, 2, overlapped=True), auto_workers(8, 16, True), auto_workers(8, 4, False)
        (1, 8, 4)
    """
    free = max(1, cores - 1 if overlapped else cores)
    return max(d for d in range(1, num_envs + 1) if num_envs % d == 0 and d <= free)


def _steps_mujoco(task_id: str) -> bool:
    """Whether ``task_id``'s env steps MuJoCo (a family registered with ``kinematics=True``)."""
    from firl_torchrl.envs.registry import task_info

    try:
        return bool(task_info(task_id)["kinematics"])
    except ValueError:
        return False


def _choice(cfg: DictConfig, key: str) -> bool | str:
    value = OmegaConf.select(cfg, key)
    if isinstance(value, bool) or value == "auto":
        return value
    raise RecipeError(f"{key}={value!r} must be true, false or auto; e.g. {key}=auto.")


def resolve_speed(cfg: DictConfig, n_iters: int | None = None) -> DictConfig:
    """A copy of ``cfg`` with the speed keys' ``auto`` replaced by what this run uses.

    The fast path is ``compile=true``, ``optim.fused=true``, ``collector.sync=false``
    (collection overlapped with the update, :mod:`firl_torchrl.recipes.overlap`); ``auto``
    takes it for a MuJoCo task (the sloped gymnasium walkers, dm_control, Spot) trained for
    at least :data:`AUTO_MIN_ITERATIONS` iterations, and the exact path (eager loss, Adam's
    for-loop step, collect-then-update) otherwise, which keeps the published
    ``DirectionalTerrain`` demo and the short test runs as they were. ``compile=auto`` where
    torch.compile cannot run (no C++ compiler) prints one line and stays eager.
    ``collector.num_workers=auto``: :func:`auto_workers` of the cores here. ``backend=ray``
    keeps ``sync=true``.

    Raises:
        RecipeError: a speed key that is neither true, false nor auto, or
            ``collector.sync=false`` with ``backend=ray``.
    """
    cfg = copy.deepcopy(cfg)
    n_iters = num_iterations(cfg) if n_iters is None else n_iters
    fast = _steps_mujoco(str(cfg.task.id)) and n_iters >= AUTO_MIN_ITERATIONS
    ray = cfg.collector.backend == "ray"
    sync = _choice(cfg, "collector.sync")
    if sync == "auto":
        sync = ray or not fast
    if not sync and ray:
        raise RecipeError(
            "collector.sync=false (overlapped collection) runs its own worker processes; "
            "with collector.backend=ray set collector.sync=true."
        )
    workers = cfg.collector.num_workers
    if workers == "auto":
        if sync and cfg.collector.backend == "direct":
            workers = 1
        else:
            workers = auto_workers(int(cfg.task.num_envs), _cpu_count(), overlapped=not sync)
    fused = _choice(cfg, "optim.fused")
    comp = _choice(cfg, "compile")
    if comp == "auto":
        comp = fast
        if comp:
            try:
                check_compile(OmegaConf.merge(cfg, {"compile": True}))
            except RecipeError as err:
                why = str(err).split("; ")[0].removeprefix("compile=true: ")
                print(f"compile=auto: the loss stays eager ({why}; install one to compile it).")
                comp = False
    cfg.collector.sync = bool(sync)
    cfg.collector.num_workers = workers
    cfg.optim.fused = fast if fused == "auto" else fused
    cfg.compile = comp
    return cfg


def check_compile(cfg: DictConfig) -> bool:
    """``cfg.compile`` as a bool, after checking that ``torch.compile`` can run here.

    Raises:
        RecipeError: ``compile`` is not a bool, dynamo does not support this Python or
            platform, or no C++ compiler for inductor's CPU code is on ``PATH``.
    """
    import shutil

    value = OmegaConf.select(cfg, "compile", default=False)
    if not isinstance(value, bool):
        raise RecipeError(
            f"compile={value!r} must be true or false here (auto is resolved by "
            "resolve_speed); e.g. compile=true."
        )
    if not value:
        return False
    import torch._dynamo

    if not torch._dynamo.is_dynamo_supported():
        raise RecipeError(
            "compile=true: torch.compile is not supported by this Python/torch build "
            f"(torch {torch.__version__}); set compile=false."
        )
    if str(cfg.device).startswith("cpu") and not any(
        shutil.which(c) for c in (os.environ.get("CXX", "c++"), "g++", "clang++")
    ):
        raise RecipeError(
            "compile=true: torch.compile's CPU backend (inductor) needs a C++ compiler and "
            "none (c++, g++, clang++ or $CXX) is on PATH; install one (e.g. apt install "
            "g++) or set compile=false."
        )
    return True


#: the line ``train`` prints (with the bar on) before a run whose loss is compiled starts
COMPILE_NOTE = (
    "note: compile=true: torch.compile of the {method} loss runs at the first update, about "
    "20-40 s on CPU before the first iteration ends (compile=false skips it)."
)


def loss_and_total(loss_module: nn.Module) -> Any:
    """One minibatch's loss, eager: ``batch -> (loss output, sum of its loss_* entries)``."""

    def loss_and_total(batch: TensorDictBase) -> tuple[TensorDictBase, torch.Tensor]:
        out = loss_module(batch)
        return out, total_loss(out)

    return loss_and_total


def compile_loss(loss_module: nn.Module) -> Any:
    """``torch.compile`` of one minibatch's loss: ``batch -> (loss output, sum of loss_*)``.

    The forward and (through AOTAutograd) the backward of the loss run as compiled graphs;
    the non-finite check, the gradient clipping, the optimiser step and the target update
    stay eager, so ``optim.anneal_lr`` and checkpoints work as without it. The first
    minibatch compiles (tens of seconds on a CPU, :data:`COMPILE_NOTE`); the updates equal the eager ones within float32 rounding (tests/test_speed_paths.py).
    """
    return torch.compile(loss_and_total(loss_module))


def compile_estimator(estimator: nn.Module) -> nn.Module:
    """The fast path's value estimator: one with a ``compile_terms`` method
    (:class:`~firl_torchrl.objectives.RiskPremiumGAE`: ``V`` on ``[x; x']``, the event head,
    the target's ``V'``, ``kappa`` and the head's targets, once per epoch) gets its network part
    compiled, with TorchRL's GAE kernel after it eager (its shapes follow the episodes' ends);
    any other is returned as it is (TorchRL's GAE on a scalar critic: one network call). The
    first epoch compiles (seconds on a CPU); the values equal the eager ones within float32
    rounding (tests/test_speed_paths.py)."""
    compile_terms = getattr(estimator, "compile_terms", None)
    return compile_terms() if callable(compile_terms) else estimator


def num_iterations(cfg: DictConfig) -> int:
    """Whole batches covering ``collector.total_frames`` (rounded up, as TorchRL's collectors
    do; ``firl train`` says so in one line), capped by ``max_iterations``."""
    fpb = int(cfg.collector.frames_per_batch)
    n = max(1, -(-int(cfg.collector.total_frames) // fpb))
    if cfg.max_iterations is not None:
        n = min(n, int(cfg.max_iterations))
    return n


def total_loss(out: TensorDictBase) -> torch.Tensor:
    """The sum of the ``loss_*`` entries of a loss module's output."""
    return sum(v for k, v in out.items() if k.startswith("loss_"))
