r"""The training loop of every recipe, top to bottom (CleanRL-style, TorchRL components).

``train(cfg)`` runs one method on one task from a composed recipe
(:func:`~firl_torchrl.recipes.config.compose`) and returns a :class:`TrainResult`. The loop
knows no method: the method's config builds its critic, loss and value estimator
(:func:`build_modules`), and a loss that acts on each collected batch (CPPO's dual update)
does it through its per-batch hooks (:mod:`firl_torchrl.objectives.hooks`).

Reproducibility and resume. The global RNGs are seeded from ``cfg.seed``; every
``checkpoint.every`` iterations (a *segment*) the collector's envs are re-seeded with
``seed + 1_000_003 * segment`` and reset, and a checkpoint is written right before that
boundary. The data of a segment is therefore a function of the weights, the optimiser and
the RNG states saved in the checkpoint, and nothing else: ``resume=<run dir>`` continues
bit for bit the way the uninterrupted run would have. (A checkpoint written at exit in the
middle of a segment resumes with a fresh reset there: correct, but not bit-identical to the
run that was not stopped.) The cost of the boundary resets is one truncated episode per env
per segment (bootstrapped by GAE like any truncation).

Ctrl-C (SIGINT). The loop stops at the next iteration boundary (right after the batch in
hand is collected, or after the update on it), never inside a minibatch step: the first
SIGINT only sets a flag (:class:`_DeferredInterrupt`), the loop raises ``KeyboardInterrupt``
at its next check, writes the checkpoint of the iterations it completed and returns with
``interrupted=True`` (``firl train`` then exits 130). A second SIGINT raises at once. Why
deferred: a ``KeyboardInterrupt`` raised inside a TensorDict ``with params.to_module(...)``
block (TorchRL's losses and value estimators run their networks in one) is turned into
``RuntimeError: Converting a tensordict to boolean value`` by tensordict 0.15's
``__exit__`` (it returns the restored TensorDict, which Python then tests for truth), so a
Ctrl-C that landed inside the loss ended the run with a traceback and exit 1. A process
that inherited SIGINT as ignored (a ``cmd &`` job of a non-interactive shell: the shell sets
SIG_IGN, and Python then installs no KeyboardInterrupt handler) keeps ignoring it, as every
Python program does: such a run stops on SIGTERM, not SIGINT.

A loss entry ``loss_*`` that turns non-finite raises :class:`NonFiniteLossError` naming the
iteration and the key, before the optimiser step; the run folder keeps its last good
checkpoint (nothing is written on that path).
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from torch import nn
from tqdm.auto import tqdm

from firl_torchrl._deprecated import moved
from firl_torchrl.keys import (
    EPISODE_FINSLER,
    EPISODE_PEAK_FORCE,
    SHAPING_COEF,
    TASK_FALL,
    TASK_SUCCESS,
)
from firl_torchrl.objectives.hooks import batch_hooks, run_batch_hooks
from firl_torchrl.recipes import checkpoint, graph, speed
from firl_torchrl.recipes.config import RecipeError, to_yaml
from firl_torchrl.recipes.overlap import flat_parameters
from firl_torchrl.risk import cvar

__all__ = [
    "NonFiniteLossError",
    "SEGMENT_SEED_STRIDE",
    "TrainResult",
    "build_modules",
    "check_backend",
    "check_config",
    "check_device",
    "check_logger",
    "train",
]

#: env seed of segment ``s``: ``seed + SEGMENT_SEED_STRIDE * s``
SEGMENT_SEED_STRIDE = 1_000_003
#: episodes kept for the running training metrics (CVaR, success)
WINDOW = 200


class NonFiniteLossError(FloatingPointError):
    """A loss term became NaN/inf; ``iteration`` (1-based) and ``key`` say where."""

    def __init__(self, iteration: int, key: str, value: float) -> None:
        self.iteration, self.key, self.value = iteration, key, value
        super().__init__(
            f"non-finite loss at iteration {iteration}: {key} = {value}. Training stopped "
            "before the optimiser step; the run folder keeps its last good checkpoint. "
            "Lower optim.lr or task.cost_coef, or check the env's observations."
        )


@dataclass
class TrainResult:
    """What :func:`train` returns: the run folder, the modules and the per-iteration log."""

    run_dir: Path
    iterations: int
    frames: int
    actor: torch.nn.Module
    critic: torch.nn.Module
    loss: torch.nn.Module
    history: list[dict[str, float]] = field(default_factory=list)
    #: the run stopped at Ctrl-C (after writing its checkpoint)
    interrupted: bool = False
    #: per iteration, CPU seconds (not logged: timings): ``"learner"`` this process's,
    #: ``"collect"`` the collection's (the workers' when overlapped)
    cpu: list[dict[str, float]] = field(default_factory=list)
    #: the observation's running statistics (``task.obs_norm``; ``None`` when off)
    obs_norm: Any = None

    @property
    def policy(self) -> torch.nn.Module:
        """The actor as a user runs it on the raw env: behind the frozen observation
        normalisation of the run (:func:`~firl_torchrl.recipes.graph.normalized_policy`), or
        the actor itself without ``task.obs_norm``."""
        return graph.normalized_policy(self.actor, self.obs_norm)


def _episode_stats(data, fall_penalty: float) -> dict[str, torch.Tensor]:
    """Per finished episode of a batch: cost (``sum F dt + penalty * fall``), impact, flags."""
    nxt = data["next"]
    done = nxt["done"].squeeze(-1)
    fall = nxt.get(TASK_FALL).squeeze(-1)[done].float()
    return {
        "cost": nxt.get(EPISODE_FINSLER).squeeze(-1)[done] + fall_penalty * fall,
        "impact": nxt.get(EPISODE_PEAK_FORCE).squeeze(-1)[done],
        "success": nxt.get(TASK_SUCCESS).squeeze(-1)[done].float(),
        "fall": fall,
    }


#: config keys that count something and must be >= 1
POSITIVE_KEYS = (
    "collector.total_frames",
    "collector.frames_per_batch",
    "ppo.epochs",
    "ppo.mini_batch_size",
    "checkpoint.every",
    "log_every",
    "torch_threads",
    "task.num_envs",
)
#: config keys that are numbers in a range: ``key -> (low, high, low inclusive, example)``
RANGE_KEYS = {
    "optim.lr": (0.0, math.inf, False, "3e-4"),
    "optim.eps": (0.0, math.inf, False, "1e-5"),
    "optim.max_grad_norm": (0.0, math.inf, False, "0.5"),
    "optim.weight_decay": (0.0, math.inf, True, "0"),
    "task.gamma": (0.0, 1.0, False, "0.99"),
    "ppo.gamma": (0.0, 1.0, False, "0.99"),
    "ppo.lmbda": (0.0, 1.0, True, "0.95"),
    "ppo.clip_epsilon": (0.0, math.inf, False, "0.2"),
    "ppo.entropy_anneal_frac": (0.0, 1.0, False, "0.5"),
}


def linear_anneal(
    start: float, final: float, iteration: int, iterations: int, frac: float = 1.0
) -> float:
    """The linear schedule ``start + (final - start) * min(1, i / (frac * N))``.

    ``start`` at iteration ``i = 0``, ``final`` from ``i = frac * N`` on (``N`` iterations in
    the run, ``0 < frac <= 1``), held there. The entropy bonus's anneal
    (``ppo.entropy_final``, ``ppo.entropy_anneal_frac``); a function of the iteration alone,
    so a resumed run continues it exactly.

    Examples:
        >>> [round(linear_anneal(0.1, 0.0, i, 10, frac=0.5), 3) for i in (0, 1, 5, 9)]
        [0.1, 0.08, 0.0, 0.0]
    """
    return start + (final - start) * min(1.0, iteration / (frac * iterations))


def check_entropy_final(cfg: DictConfig) -> float | None:
    """``ppo.entropy_final`` as a float (``None`` when null).

    Raises:
        RecipeError: it is negative or not a finite number.
    """
    value = cfg.ppo.get("entropy_final")
    if value is None:
        return None
    try:
        final = float(value)
    except (TypeError, ValueError):
        final = math.nan
    if not (math.isfinite(final) and final >= 0):
        raise RecipeError(
            f"ppo.entropy_final={value!r} must be a number >= 0 (or null for a constant "
            "bonus), e.g. ppo.entropy_final=0.0."
        )
    return final


def entropy_schedule(cfg: DictConfig, loss_module: nn.Module):
    """``iteration -> coefficient`` of the entropy anneal, or ``None`` when
    ``ppo.entropy_final`` is null. The start is the loss's own ``entropy_coeff``.

    Raises:
        RecipeError: ``ppo.entropy_final`` negative or not a number, or a loss without one
            scalar ``entropy_coeff`` buffer (a per-head mapping cannot be annealed as one).
    """
    final = check_entropy_final(cfg)
    if final is None:
        return None
    coeff = getattr(loss_module, "entropy_coeff", None)
    if not isinstance(coeff, torch.Tensor) or getattr(loss_module, "_entropy_coeff_map", None):
        raise RecipeError(
            f"ppo.entropy_final={final:g}: the loss {type(loss_module).__name__} has no scalar "
            "entropy_coeff to anneal; set ppo.entropy_final=null."
        )
    start, frac = float(coeff), float(cfg.ppo.entropy_anneal_frac)
    n_iters = speed.num_iterations(cfg)
    return lambda it: linear_anneal(start, final, it, n_iters, frac)


def check_config(cfg: DictConfig) -> None:
    """Reject a recipe that cannot train, before anything is built or written.

    Counts (:data:`POSITIVE_KEYS`, ``max_iterations``) must be positive integers,
    ``frames_per_batch`` a multiple of ``mini_batch_size``, and every CVaR level
    ``method.loss.alpha`` / ``method.value.alpha`` in ``(0, 1]``
    (:func:`firl_torchrl.risk.check_alpha`), the device one this torch has
    (:func:`check_device`), the logger's and the collector backend's optional packages
    installed (:func:`check_logger`, :func:`check_backend`).

    Raises:
        RecipeError: one line naming the key, the value and the fix.
    """
    from firl_torchrl.risk import check_alpha

    for key in POSITIVE_KEYS + (("max_iterations",) if cfg.max_iterations is not None else ()):
        value = OmegaConf.select(cfg, key)
        try:  # a resumed run's overrides arrive as strings ("3")
            count = float(value)
        except (TypeError, ValueError):
            count = math.nan
        if not (count.is_integer() and count >= 1):
            raise RecipeError(
                f"{key}={value!r} must be a positive integer (>= 1); set {key}=1 or more."
            )
    for key, (low, high, closed, example) in RANGE_KEYS.items():
        value = OmegaConf.select(cfg, key)
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = math.nan
        above = number >= low if closed else number > low
        if not (above and number <= high and math.isfinite(number)):
            where = (
                f"in {'[' if closed else '('}{low:g}, {high:g}]"
                if high < math.inf
                else (f">= {low:g}" if closed else f"> {low:g}")
            )
            raise RecipeError(f"{key}={value!r} must be {where}, e.g. {key}={example}.")
    check_entropy_final(cfg)
    workers = OmegaConf.select(cfg, "collector.num_workers")
    if workers != "auto":
        try:
            count = float(workers)
        except (TypeError, ValueError):
            count = math.nan
        if not (count.is_integer() and count >= 1):
            raise RecipeError(
                f"collector.num_workers={workers!r} must be a positive integer or auto, e.g. "
                "collector.num_workers=auto."
            )
    fpb, mbs = int(cfg.collector.frames_per_batch), int(cfg.ppo.mini_batch_size)
    if fpb % mbs:
        raise RecipeError(
            f"collector.frames_per_batch={fpb} must be a multiple of ppo.mini_batch_size={mbs}."
        )
    for node in ("loss", "value"):
        sub = cfg.method.get(node)
        if isinstance(sub, DictConfig) and "alpha" in sub:
            try:
                check_alpha(sub.alpha, name=f"method.{node}.alpha")
            except ValueError as err:
                raise RecipeError(str(err)) from None
    check_device(cfg)
    check_logger(cfg)
    check_backend(cfg)


#: ``collector.backend`` values (:func:`~firl_torchrl.recipes.graph.make_collector`)
BACKENDS = ("direct", "process", "ray")


def check_backend(cfg: DictConfig) -> None:
    """``collector.backend`` is one of :data:`BACKENDS`, and ``ray`` is installed for
    ``backend=ray``, checked before anything is built or written.

    Raises:
        RecipeError: one line naming the value and the fix.
    """
    backend = OmegaConf.select(cfg, "collector.backend")
    if backend not in BACKENDS:
        raise RecipeError(
            f"collector.backend={backend!r} must be one of {', '.join(BACKENDS)}; e.g. "
            "collector.backend=direct."
        )
    if backend == "ray" and not _importable("ray"):
        raise RecipeError(
            "collector.backend=ray needs ray, which is not installed here: pip install "
            "'firl-torchrl[distributed]', or use collector=single."
        )


#: the optional package each TorchRL logger node imports when it is built:
#: ``logger=<name> -> (module, pip package)``
LOGGER_DEPENDENCIES = {
    "tensorboard": ("tensorboard", "tensorboard"),
    "wandb": ("wandb", "wandb"),
}


def _importable(module: str) -> bool:
    """Whether ``module`` can be imported here (found on the path; nothing is imported)."""
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def check_logger(cfg: DictConfig) -> None:
    """The logger's optional package is installed (``logger=tensorboard`` needs tensorboard,
    ``logger=wandb`` wandb), checked before anything is built or written.

    Raises:
        RecipeError: one line naming the logger, the missing package and the fix.
    """
    target = str(OmegaConf.select(cfg, "logger._target_", default="") or "").lower()
    for name, (module, package) in LOGGER_DEPENDENCIES.items():
        if name in target and not _importable(module):
            raise RecipeError(
                f"logger={name} needs the package {package!r}, which is not installed here; "
                f"pip install {package}, or use logger=csv (the default)."
            )


def check_device(cfg: DictConfig) -> None:
    """``device`` names a device this torch build has (``cpu``, ``cuda``, ``cuda:<i>``,
    ``mps``), checked before anything is built or written.

    Raises:
        RecipeError: an unknown device string, or a CUDA / MPS device this torch build or
            machine does not have (one line with the fix).
    """
    value = str(cfg.device)
    try:
        device = torch.device(value)
    except (RuntimeError, ValueError):
        raise RecipeError(
            f"device={value!r} is not a torch device; e.g. device=cpu or device=cuda."
        ) from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            why = (
                "this torch build has no CUDA support"
                if torch.version.cuda is None
                else "no CUDA GPU is visible here"
            )
            raise RecipeError(
                f"device={value}: {why} (torch {torch.__version__}); use device=cpu, or "
                "install a CUDA build of torch on a machine with a GPU."
            )
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise RecipeError(
                f"device={value}: only {count} CUDA device(s) here (cuda:0 to cuda:{count - 1})."
            )
    elif device.type == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            raise RecipeError(f"device={value}: MPS is not available here; use device=cpu.")
    elif device.type != "cpu":
        raise RecipeError(f"device={value}: the recipes run on cpu, cuda or mps; e.g. device=cpu.")


def _cause(err: BaseException) -> str:
    """The innermost cause of a (hydra) instantiation error, as one line."""
    from hydra.errors import InstantiationException

    while isinstance(err, InstantiationException) and err.__cause__ is not None:
        err = err.__cause__
    return " ".join(str(err).split()) or type(err).__name__


def build_modules(cfg: DictConfig, seed: int) -> tuple[nn.Module, nn.Module, nn.Module, nn.Module]:
    """The seeded actor, critic, loss module and value estimator of ``cfg``.

    The method's config builds them: ``method.critic`` names a builder of the critic
    registry (:data:`~firl_torchrl.recipes.graph.CRITICS`), ``method.loss`` is instantiated
    with the networks it takes (:func:`~firl_torchrl.recipes.graph.make_loss`) and builds its
    own value estimator from ``method.value``
    (:func:`~firl_torchrl.recipes.graph.make_value_estimator`).

    Raises:
        RecipeError: a node rejects its config (e.g. ``method.num_quantiles=0`` or a bad
            ``method.loss`` argument); the message is the node's own, prefixed with the
            config key, without hydra's instantiation traceback.
    """
    from hydra.errors import InstantiationException

    checkpoint.seed_everything(seed)
    try:
        probe = graph.make_env_factory(cfg, seed)()
    except ImportError as err:  # a task whose optional package is missing (Spot: quadruped)
        raise RecipeError(f"task.id={cfg.task.id}: {_cause(err)}") from None
    where = f"hidden={list(cfg.hidden)}"
    try:
        actor = graph.make_actor(probe, list(cfg.hidden))
        spec = graph.critic_spec(cfg)
        where = ", ".join(
            [f"method.critic={cfg.method.critic}"]
            + [f"method.{key}={cfg.method.get(key)}" for key in spec.reads]
        )
        critic = graph.make_critic(probe, cfg)
        where = "method.loss"
        loss_module = graph.make_loss(cfg, actor, critic)
        where = "method.value"
        advantage = graph.make_value_estimator(cfg, loss_module)
    except RecipeError:
        raise
    except (InstantiationException, ValueError, TypeError) as err:
        raise RecipeError(f"{where}: {_cause(err)}") from err
    finally:
        probe.close()
    return actor, critic, loss_module, advantage


def _checked_total_loss(
    out: TensorDictBase, iteration: int, total: torch.Tensor | None = None
) -> torch.Tensor:
    """``total``, the sum of the ``loss_*`` entries of ``out`` (:func:`~firl_torchrl.recipes.speed.total_loss` when not
    given), checked for NaN/inf.

    Raises:
        NonFiniteLossError: the sum is not finite; names the first non-finite term.
    """
    if total is None:
        total = speed.total_loss(out)
    if not torch.isfinite(total).all():  # one check; then name the term
        terms = {k: v for k, v in out.items() if k.startswith("loss_")}
        key, value = next(
            ((k, v) for k, v in terms.items() if not torch.isfinite(v).all()),
            ("loss (sum of the loss_* terms)", total),
        )
        raise NonFiniteLossError(iteration, key, float(value.detach().sum()))
    return total


def epoch_minibatches(data: TensorDictBase, mini_batch_size: int) -> Iterator[TensorDictBase]:
    """One epoch's minibatches of ``data`` (flattened), drawn as TorchRL's
    ``ReplayBuffer(LazyTensorStorage, SamplerWithoutReplacement)`` draws them after
    ``rb.empty(); rb.extend(data)``: the rows of ``torch.randperm(n)`` in order, ``n /
    mini_batch_size`` batches of ``mini_batch_size``.

    Bit-equal to the replay buffer, RNG included: its sampler draws the permutation at the
    first ``sample()`` and a second one (which the next epoch's ``empty()`` discards) when the
    last batch empties its list, i.e. right before the last batch is returned; this draws
    both at the same points (``tests/test_speed_paths.py``). It gathers the shuffled rows
    once and hands out views, instead of copying the batch into a storage and indexing it
    per minibatch (docs/bench_update_profile.md).

    Examples:
        >>> from tensordict import TensorDict
        >>> _ = torch.manual_seed(0)
        >>> td = TensorDict({"x": torch.arange(8)}, [8])
        >>> [b["x"].tolist() for b in epoch_minibatches(td, 4)]
        [[4, 0, 7, 3], [2, 5, 1, 6]]
    """
    flat = data.reshape(-1)
    n = flat.shape[0]
    if n % mini_batch_size:
        raise ValueError(
            f"{n} rows do not split into minibatches of mini_batch_size={mini_batch_size}."
        )
    shuffled = flat[torch.randperm(n)]
    count = n // mini_batch_size
    for i in range(count):
        if i == count - 1:
            torch.randperm(n)  # the sampler's refill when its list runs out
        yield shuffled[i * mini_batch_size : (i + 1) * mini_batch_size]


def _update_epoch(
    data: TensorDictBase,
    mini_batch_size: int,
    loss_module: nn.Module,
    optim: torch.optim.Optimizer,
    max_grad_norm: float,
    iteration: int,
    sums: dict[str, list],
    target_updater: Any = None,
    loss_fn: Any = None,
    groups: list | None = None,
) -> None:
    """One epoch of minibatch updates on ``data``; adds the loss's scalars to ``sums``
    (``{key: [sum, count]}``: a key that only some minibatches output, such as
    ``loss_premium`` with ``head_epochs``, is averaged over those);
    ``target_updater`` (:func:`~firl_torchrl.recipes.graph.make_target_updater`) moves the
    target critic after each step;
    ``loss_fn`` (:func:`~firl_torchrl.recipes.speed.loss_and_total` of ``loss_module`` by
    default, or its :func:`~firl_torchrl.recipes.speed.compile_loss`) computes each minibatch's loss output and total;
    ``groups`` (:func:`~firl_torchrl.recipes.graph.clip_groups`; default: all the loss's
    parameters in one) are clipped at ``max_grad_norm`` each."""
    loss_fn = loss_fn or speed.loss_and_total(loss_module)
    groups = [list(loss_module.parameters())] if groups is None else groups
    for batch in epoch_minibatches(data, mini_batch_size):
        out, total = loss_fn(batch)
        total = _checked_total_loss(out, iteration, total)
        total.backward()
        for group in groups:
            torch.nn.utils.clip_grad_norm_(group, max_grad_norm)
        optim.step()
        optim.zero_grad(set_to_none=True)
        if target_updater is not None:
            target_updater.step()
        scalars = [k for k, v in out.items() if v.numel() == 1]
        values = torch.cat([out[k].detach().reshape(1) for k in scalars])
        for key, value in zip(scalars, values.tolist()):
            acc = sums.setdefault(key, [0.0, 0])
            acc[0] += value
            acc[1] += 1


class _DeferredInterrupt:
    """SIGINT during the training loop: the first one sets :attr:`requested`, which
    :meth:`check` (called at the loop's safe points) turns into ``KeyboardInterrupt``; a
    second one raises at once. Installed only in the main thread and only where SIGINT is
    not ignored (an inherited ``SIG_IGN`` is kept); the previous handler is restored on exit.

    Examples:
        >>> stop = _DeferredInterrupt()
        >>> stop._handle(signal.SIGINT, None)  # what the first Ctrl-C does
        >>> stop.requested
        True
        >>> try:
        ...     stop.check()
        ... except KeyboardInterrupt:
        ...     print("stopped at the safe point")
        stopped at the safe point
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> _DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            previous = signal.getsignal(signal.SIGINT)
            if previous not in (signal.SIG_IGN, None):  # None: a handler set outside Python
                self._previous = previous
                signal.signal(signal.SIGINT, self._handle)
                self._installed = True
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a SIGINT came since :meth:`__enter__`."""
        if self.requested:
            raise KeyboardInterrupt

    def __exit__(self, *exc: Any) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False


def _window_metrics(window: dict[str, deque]) -> dict[str, float]:
    """CVaR_0.1 of the episode cost and impact, success and fall rates of the window."""
    if not window["cost"]:
        return {}
    return {
        "train/episode_cost_cvar0.1": float(
            cvar(torch.tensor(list(window["cost"])), 0.1, tail="upper")
        ),
        "train/impact_cvar0.1": float(
            cvar(torch.tensor(list(window["impact"])), 0.1, tail="upper")
        ),
        "train/success_rate": sum(window["success"]) / len(window["success"]),
        "train/fall_rate": sum(window["fall"]) / len(window["fall"]),
    }


def _shown(value: float | None, fmt: str) -> str:
    """A bar value, ``"-"`` until there is one (no episode has ended yet)."""
    return "-" if value is None or not math.isfinite(value) else format(value, fmt)


def train(cfg: DictConfig) -> TrainResult:
    """Train ``cfg.method`` on ``cfg.task``; see the module docstring.

    The recipe is checked (:func:`check_config`) and the modules are built before the run
    folder is made, so a bad recipe leaves nothing behind.

    Each iteration: **collect** a batch (a segment boundary re-seeds and resets the envs);
    per epoch, **estimate** the advantage (``method.value``) and run the loss's per-batch
    hooks (:mod:`firl_torchrl.objectives.hooks`), then **update** on its minibatches;
    **log** the iteration's row (the loss's scalars averaged over the updates, the hooks'
    statistics, the episode window); **checkpoint** at a segment boundary.

    Raises:
        FileNotFoundError: ``resume`` names a folder without a checkpoint.
        NonFiniteLossError: a loss term became non-finite.
        RecipeError: an inconsistent recipe (e.g. frames_per_batch vs num_envs), a bad
            value (``collector.total_frames=0``, ``method.loss.alpha=1.5``), or a ``resume``
            folder whose checkpoint.pt is not a firl checkpoint.
    """
    check_config(cfg)
    cfg = speed.resolve_speed(cfg)
    use_compile = speed.check_compile(cfg)
    n_iters = speed.num_iterations(cfg)
    overlap = not cfg.collector.sync
    torch.set_num_threads(int(cfg.torch_threads))
    run_dir, ckpt = checkpoint.open_run(cfg)

    fpb, epochs = int(cfg.collector.frames_per_batch), int(cfg.ppo.epochs)
    mbs = int(cfg.ppo.mini_batch_size)
    every = int(cfg.checkpoint.every)
    seed = int(cfg.seed)
    # read once: an OmegaConf attribute lookup costs tens of microseconds per update
    max_grad_norm = float(cfg.optim.max_grad_norm)
    anneal_lr, lr0 = bool(cfg.optim.anneal_lr), float(cfg.optim.lr)
    fall_penalty = float(cfg.task.fall_penalty)
    log_every = int(cfg.log_every)

    # --- modules, loss, optimiser (seeded) ------------------------------------------
    actor, critic, loss_module, advantage = build_modules(cfg, seed)
    hooks = batch_hooks(loss_module)
    entropy_at = entropy_schedule(cfg, loss_module)
    if use_compile and cfg.progress:  # the first update compiles for tens of seconds
        print(speed.COMPILE_NOTE.format(method=cfg.method.name), file=sys.stderr, flush=True)
    loss_fn = speed.compile_loss(loss_module) if use_compile else speed.loss_and_total(loss_module)
    optim = graph.make_optimizer(cfg, loss_module)
    target_updater = graph.make_target_updater(cfg, loss_module)
    groups = graph.clip_groups(cfg, loss_module)
    if use_compile:  # firl: the estimator's network part too
        advantage = speed.compile_estimator(advantage)
    if target_updater is None:
        target_params = {}
    elif hasattr(loss_module, "target_estimator_kwargs"):  # firl: the plain target module
        target_params = loss_module.target_estimator_kwargs()
    else:
        target_params = {"target_params": loss_module.target_critic_network_params}

    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        key = "run_dir" if cfg.run_dir or cfg.resume else "runs_root"
        raise RecipeError(
            f"{key}={cfg.run_dir or cfg.resume or cfg.runs_root}: cannot create the run folder "
            f"{str(run_dir)!r} ({err.strerror or err}); choose a writable folder."
        ) from None
    saved = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    saved.resume = None
    saved.run_dir = str(run_dir)
    (run_dir / "config.yaml").write_text(to_yaml(saved))

    # --- data: collector + replay buffer --------------------------------------------
    logger = graph.make_logger(
        cfg, run_dir, resume_step=None if ckpt is None else int(ckpt["frames"])
    )
    obs_norm = graph.make_obs_norm(cfg)  # the shared observation statistics, or None
    shaping = graph.make_shaping_stats(cfg)  # the shared state of task.cost_rule=auto, or None
    collector = graph.make_collector(
        cfg, actor, seed, total_frames=n_iters * fpb, obs_norm=obs_norm, shaping_stats=shaping
    )

    start, frames, history = 0, 0, []
    window: dict[str, deque] = {
        k: deque(maxlen=WINDOW) for k in ("cost", "impact", "success", "fall")
    }
    if ckpt is not None:
        start, frames, history = checkpoint.load_resume_state(ckpt, loss_module, optim, window)
        if obs_norm is not None:  # (in place: the workers' envs share these tensors)
            obs_norm.update_(TensorDict(ckpt["obs_norm"], []))
        if shaping is not None and ckpt.get("shaping") is not None:  # (in place, likewise)
            shaping.update_(TensorDict(ckpt["shaping"], []))
    else:
        checkpoint.seed_everything(seed + 1)
    if ckpt is not None and not overlap:  # the collector's policy gets the restored weights
        collector.update_policy_weights_()

    def segment_seed(i: int) -> int:
        return seed + SEGMENT_SEED_STRIDE * (i // every)

    def state(iteration: int) -> dict[str, Any]:
        return {
            "iteration": iteration,
            "frames": done_frames,  # of completed iterations (an interrupted one is redone)
            "loss": loss_module.state_dict(),  # (with its value estimator's buffers)
            "actor": actor.state_dict(),
            "critic": critic.state_dict(),
            "optim": optim.state_dict(),
            "rng": checkpoint.rng_state(),
            "window": {k: list(v) for k, v in window.items()},
            "history": history,
            "config": to_yaml(saved),
            # overlapped collection: the actor weights batch `iteration` is collected with
            # (those before the update on batch iteration - 1), so that resume continues
            # exactly
            "behaviour_actor": behaviour.get(iteration),
            # the observation statistics the next batch is collected from (task.obs_norm;
            # overlapped: as the worker had them when it finished batch iteration - 1)
            "obs_norm": None
            if obs_norm is None
            else (obs_norm if norm_at is None else norm_at).clone().to_dict(),
            # the running state of task.cost_rule=auto, the same way
            "shaping": None
            if shaping is None
            else (shaping if shaping_at is None else shaping_at).clone().to_dict(),
        }

    bar = tqdm(
        total=n_iters * fpb,
        initial=start * fpb,
        unit="frames",
        unit_scale=True,
        disable=not cfg.progress,
        desc=f"{cfg.method.name} {cfg.task.id}",
        dynamic_ncols=True,
    )
    completed, failed, interrupted, done_frames = start, False, False, frames
    # overlapped collection: iteration -> the actor weights its batch is collected with
    behaviour: dict[int, torch.Tensor] = {}
    # overlapped collection with task.obs_norm (task.cost_rule=auto): the statistics (the
    # shaping's running state) at the last receive
    norm_at: TensorDictBase | None = None
    shaping_at: TensorDictBase | None = None
    cpu_rows: list[dict[str, float]] = []
    stop = _DeferredInterrupt().__enter__()  # left in the finally below
    try:
        if overlap:  # the first request: on resume, the weights the checkpoint recorded
            first = None if ckpt is None else ckpt.get("behaviour_actor")
            behaviour[start] = flat_parameters(actor) if first is None else first
            collector.send(start, behaviour[start], segment_seed(start))
        else:
            stream = iter(collector)
        for it in range(start, n_iters):
            stop.check()  # Ctrl-C: stop here, after `completed` whole iterations
            t0, cpu0 = time.perf_counter(), time.process_time()
            # --- collect (a segment boundary re-seeds and resets the envs) ----------
            if overlap:
                # batch it (collected with the weights before the last update); the
                # workers start on batch it + 1 with the current weights at once
                data = collector.receive()
                cpu_collect = collector.last_cpu_s
                if obs_norm is not None:  # (the worker waits: the statistics hold still)
                    norm_at = obs_norm.clone()
                if shaping is not None:
                    shaping_at = shaping.clone()
                behaviour = {it: behaviour[it], it + 1: flat_parameters(actor)}
                if it + 1 < n_iters:
                    boundary = (it + 1) % every == 0
                    collector.send(
                        it + 1, behaviour[it + 1], segment_seed(it + 1) if boundary else None
                    )
            else:
                if (it % every == 0 or it == start) and hasattr(collector, "reset"):
                    # (RayCollector has no reset: Ray runs resume from fresh remote envs)
                    collector.set_seed(segment_seed(it))
                    collector.reset()
                data = next(stream)
                cpu_collect = time.process_time() - cpu0
            stop.check()  # (the weights are still those after `completed` iterations)
            frames += data.numel()
            for k, v in _episode_stats(data, fall_penalty).items():
                window[k].extend(v.tolist())
            t_collect = time.perf_counter() - t0

            if anneal_lr:
                for group in optim.param_groups:
                    group["lr"] = lr0 * group.get("lr_scale", 1.0) * (1.0 - it / n_iters)
            if entropy_at is not None:
                loss_module.entropy_coeff.fill_(entropy_at(it))
            sums: dict[str, list] = {}
            hook_stats: dict[str, float] = {}
            for epoch in range(epochs):
                # --- estimate: the advantage with this epoch's critic, then the hooks --
                with torch.no_grad():
                    advantage(data, **target_params)
                hook_stats.update(run_batch_hooks(hooks, data, epoch))
                # --- update: the minibatches of clipped PPO --------------------------
                _update_epoch(
                    data,
                    mbs,
                    loss_module,
                    optim,
                    max_grad_norm,
                    it + 1,
                    sums,
                    target_updater,
                    loss_fn,
                    groups,
                )
            if not overlap:
                collector.update_policy_weights_()

            # --- log -----------------------------------------------------------------
            dt = time.perf_counter() - t0
            row = {f"train/{k}": v for k, v in hook_stats.items()}
            if entropy_at is not None:
                row["train/entropy_coeff"] = float(loss_module.entropy_coeff)
            row.update({f"train/{k}": total / n for k, (total, n) in sums.items()})
            row.update(
                {
                    "iteration": it + 1,
                    "frames": frames,
                    "fps": fpb / dt,
                    "fps_collect": fpb / max(t_collect, 1e-9),
                    "train/reward": float(data["next", "reward"].mean()),
                }
            )
            if ("next", SHAPING_COEF) in data.keys(True):  # task.cost_rule=auto
                row["train/shaping_coef"] = float(data["next", SHAPING_COEF].mean())
            row.update(_window_metrics(window))
            cpu_rows.append({"learner": time.process_time() - cpu0, "collect": cpu_collect})
            history.append(row)
            if (it + 1) % log_every == 0:
                for k, v in row.items():
                    if k not in ("iteration", "frames") and math.isfinite(v):
                        logger.log_scalar(k, v, step=frames)
            bar.update(fpb)
            bar.set_postfix(
                fps=f"{row['fps']:.0f}",
                cvar=_shown(row.get("train/episode_cost_cvar0.1"), ".3g"),
                succ=_shown(row.get("train/success_rate"), ".2f"),
            )
            completed, done_frames = it + 1, frames
            # --- checkpoint at the segment boundary ------------------------------------
            if (it + 1) % every == 0:
                checkpoint.save_checkpoint(run_dir / checkpoint.CHECKPOINT, state(it + 1))
    except KeyboardInterrupt:
        interrupted = True
        bar.close()  # the message on its own line, not on the bar's
        print(f"interrupted after {completed} iterations; resume with resume={run_dir}")
    except NonFiniteLossError:
        failed = True  # the run folder keeps its last good checkpoint
        raise
    finally:
        bar.close()
        try:
            if not failed:
                final = state(completed)
                checkpoint.save_checkpoint(run_dir / checkpoint.CHECKPOINT, final)
                checkpoint.save_policy(run_dir / checkpoint.POLICY, final)
        finally:
            stop.__exit__()
            collector.shutdown()
        exp = getattr(logger, "experiment", None)
        if hasattr(exp, "finish"):
            exp.finish()
    return TrainResult(
        run_dir,
        completed,
        done_frames,
        actor,
        critic,
        loss_module,
        history,
        interrupted,
        cpu=cpu_rows,
        obs_norm=None if obs_norm is None else obs_norm.clone(),
    )


# moved to firl_torchrl.recipes.speed / .checkpoint (one release of the old path, with a warning)
__getattr__ = moved(
    __name__,
    {
        "resolve_run_dir": "firl_torchrl.recipes.checkpoint",
        **{
            name: "firl_torchrl.recipes.speed"
            for name in (
                "AUTO_MIN_ITERATIONS",
                "COMPILE_NOTE",
                "auto_workers",
                "check_compile",
                "compile_loss",
                "loss_and_total",
                "resolve_speed",
            )
        },
    },
)
