r"""The training loop of every recipe, top to bottom (CleanRL-style, TorchRL components).

``train(cfg)`` runs one method on one task from a composed recipe
(:func:`~firl_torchrl.recipes.config.compose`) and returns a :class:`TrainResult`. The loop
knows no method: the method's config builds its critic, loss and value estimator
(:func:`~firl_torchrl.recipes.graph.make_modules`), and a loss that acts on each collected batch (CPPO's dual update)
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
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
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
    "RunConfig",
    "SEGMENT_SEED_STRIDE",
    "TrainResult",
    "build_modules",
    "check_backend",
    "check_config",
    "check_device",
    "check_logger",
    "resolve",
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
    """``iteration -> coefficient`` of the entropy anneal of a run of ``cfg``
    (:func:`~firl_torchrl.recipes.graph.make_entropy_anneal` over
    :func:`~firl_torchrl.recipes.speed.num_iterations`), or ``None`` when
    ``ppo.entropy_final`` is null.

    Raises:
        RecipeError: ``ppo.entropy_final`` negative or not a number, or a loss without one
            scalar ``entropy_coeff`` buffer (a per-head mapping cannot be annealed as one).
    """
    if check_entropy_final(cfg) is None:
        return None
    return graph.make_entropy_anneal(cfg, loss_module, speed.num_iterations(cfg))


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


def build_modules(cfg: DictConfig, seed: int) -> tuple[nn.Module, nn.Module, nn.Module, nn.Module]:
    """The actor, critic, loss module and value estimator of ``cfg``
    (:func:`~firl_torchrl.recipes.graph.make_modules`), built right after the global RNGs
    are seeded with ``seed`` (:func:`~firl_torchrl.recipes.checkpoint.seed_everything`), as
    :func:`train` builds them.

    Raises:
        RecipeError: a node rejects its config (see
            :func:`~firl_torchrl.recipes.graph.make_modules`).
    """
    checkpoint.seed_everything(seed)
    return graph.make_modules(cfg, seed)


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
    target_updater: Any,
    loss_fn: Any,
    groups: list | None = None,
) -> None:
    """One epoch of minibatch updates on ``data``; adds the loss's scalars to ``sums``
    (``{key: [sum, count]}``: a key that only some minibatches output, such as
    ``loss_premium`` with ``head_epochs``, is averaged over those);
    ``target_updater`` (:func:`~firl_torchrl.recipes.graph.make_target_updater`; ``None``
    without a target critic) moves the target critic after each step;
    ``loss_fn`` (:func:`~firl_torchrl.recipes.speed.loss_and_total` of ``loss_module``, or
    its :func:`~firl_torchrl.recipes.speed.compile_loss`: the learner's,
    :func:`~firl_torchrl.recipes.graph.make_learner`) computes each minibatch's loss output
    and total;
    ``groups`` (:func:`~firl_torchrl.recipes.graph.clip_groups`; default: all the loss's
    parameters in one) are clipped at ``max_grad_norm`` each."""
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


@dataclass(frozen=True)
class RunConfig:
    """A recipe resolved once for one run (:func:`resolve`): the config as the run uses it,
    read-only (speed keys resolved, interpolations resolved), and the numbers the loop reads
    every iteration, read once (an OmegaConf lookup costs tens of microseconds per update)."""

    cfg: DictConfig
    iterations: int
    compile: bool
    overlap: bool
    seed: int
    frames_per_batch: int
    epochs: int
    mini_batch_size: int
    every: int
    max_grad_norm: float
    anneal_lr: bool
    lr: float
    fall_penalty: float
    log_every: int


def resolve(cfg: DictConfig) -> RunConfig:
    """``cfg`` checked (:func:`check_config`), its speed keys resolved
    (:func:`~firl_torchrl.recipes.speed.resolve_speed`, :func:`~firl_torchrl.recipes.speed.check_compile`)
    and frozen into a :class:`RunConfig`.

    Raises:
        RecipeError: as :func:`check_config` and the speed checks.
    """
    check_config(cfg)
    cfg = speed.resolve_speed(cfg)
    use_compile, n_iters = speed.check_compile(cfg), speed.num_iterations(cfg)
    cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    OmegaConf.set_readonly(cfg, True)
    return RunConfig(
        cfg,
        iterations=n_iters,
        compile=use_compile,
        overlap=not cfg.collector.sync,
        seed=int(cfg.seed),
        frames_per_batch=int(cfg.collector.frames_per_batch),
        epochs=int(cfg.ppo.epochs),
        mini_batch_size=int(cfg.ppo.mini_batch_size),
        every=int(cfg.checkpoint.every),
        max_grad_norm=float(cfg.optim.max_grad_norm),
        anneal_lr=bool(cfg.optim.anneal_lr),
        lr=float(cfg.optim.lr),
        fall_penalty=float(cfg.task.fall_penalty),
        log_every=int(cfg.log_every),
    )


def update(learner: graph.Learner, hooks: Any, data: TensorDictBase, it: int, run: RunConfig):
    """Iteration ``it``'s update on ``data``: the learning rate and entropy anneals, then per
    epoch the advantage with this epoch's critic, the loss's per-batch ``hooks``
    (:mod:`firl_torchrl.objectives.hooks`) and the minibatches of clipped PPO. Returns
    ``(sums, hook_stats)``: the loss's scalars (``{key: [sum, count]}``) and the hooks'
    statistics."""
    loss_module, optim = learner.loss, learner.optim
    if run.anneal_lr:
        for group in optim.param_groups:
            group["lr"] = run.lr * group.get("lr_scale", 1.0) * (1.0 - it / run.iterations)
    if learner.entropy_at is not None:
        loss_module.entropy_coeff.fill_(learner.entropy_at(it))
    sums: dict[str, list] = {}
    hook_stats: dict[str, float] = {}
    for epoch in range(run.epochs):
        with torch.no_grad():
            learner.advantage(data, **learner.target_params)
        hook_stats.update(run_batch_hooks(hooks, data, epoch))
        _update_epoch(
            data, run.mini_batch_size, loss_module, optim, run.max_grad_norm, it + 1, sums,
            learner.target_updater, learner.loss_fn, learner.groups,
        )  # fmt: skip
    return sums, hook_stats


class Collection:
    """The batches of a run, one per iteration, from ``collector``
    (:func:`~firl_torchrl.recipes.graph.make_collector`).

    ``collector.sync=true``: TorchRL's collector; a segment's first iteration (and a resumed
    run's first) re-seeds and resets its envs, and the policy's weights are pushed after each
    update (:meth:`updated`). ``collector.sync=false``: the overlapped workers collect batch
    ``it + 1`` with the weights before the update on batch ``it``
    (:class:`~firl_torchrl.recipes.overlap.OverlapCollector`); :meth:`state` records those
    weights and the observation statistics at the last receive, so that a resume continues
    exactly.
    """

    def __init__(self, collector: Any, actor: nn.Module, obs_norm: Any, run: RunConfig,
                 start: int, resumed: bool, shaping: Any = None) -> None:  # fmt: skip
        self.collector, self.actor, self.obs_norm, self.run = collector, actor, obs_norm, run
        self.start, self.shaping = start, shaping
        #: overlapped: iteration -> the actor weights its batch is collected with
        self.behaviour: dict[int, torch.Tensor] = {}
        #: overlapped with task.obs_norm (task.cost_rule=auto): the statistics (the
        #: shaping's running state) at the last receive
        self.norm_at: TensorDictBase | None = None
        self.shaping_at: TensorDictBase | None = None
        if resumed and not run.overlap:  # the collector's policy gets the restored weights
            collector.update_policy_weights_()

    def segment_seed(self, i: int) -> int:
        """The env seed of iteration ``i``'s segment."""
        return self.run.seed + SEGMENT_SEED_STRIDE * (i // self.run.every)

    def begin(self, behaviour_actor: torch.Tensor | None = None) -> None:
        """Start collecting at :attr:`start` (overlapped: the first request, with the weights
        a resumed checkpoint recorded)."""
        if self.run.overlap:
            first = behaviour_actor
            self.behaviour[self.start] = flat_parameters(self.actor) if first is None else first
            self.collector.send(
                self.start, self.behaviour[self.start], self.segment_seed(self.start)
            )
        else:
            self.stream = iter(self.collector)

    def collect(self, it: int, cpu0: float) -> tuple[TensorDictBase, float]:
        """Batch ``it`` and the CPU seconds its collection took (the workers' when
        overlapped; this process's since ``cpu0`` otherwise)."""
        collector, run = self.collector, self.run
        if run.overlap:
            # batch it (collected with the weights before the last update); the workers
            # start on batch it + 1 with the current weights at once
            data = collector.receive()
            if self.obs_norm is not None:  # (the worker waits: the statistics hold still)
                self.norm_at = self.obs_norm.clone()
            if self.shaping is not None:
                self.shaping_at = self.shaping.clone()
            self.behaviour = {it: self.behaviour[it], it + 1: flat_parameters(self.actor)}
            if it + 1 < run.iterations:
                boundary = (it + 1) % run.every == 0
                seed = self.segment_seed(it + 1) if boundary else None
                collector.send(it + 1, self.behaviour[it + 1], seed)
            return data, collector.last_cpu_s
        if (it % run.every == 0 or it == self.start) and hasattr(collector, "reset"):
            # (RayCollector has no reset: Ray runs resume from fresh remote envs)
            collector.set_seed(self.segment_seed(it))
            collector.reset()
        data = next(self.stream)
        return data, time.process_time() - cpu0

    def updated(self) -> None:
        """After an update: the sync collector's policy gets the new weights."""
        if not self.run.overlap:
            self.collector.update_policy_weights_()

    def state(self, iteration: int) -> dict[str, Any]:
        """The checkpoint's collection entries before batch ``iteration``: the actor weights
        it is collected with (overlapped) and the observation statistics it is collected
        from (``task.obs_norm``; overlapped: as the worker had them when it finished batch
        ``iteration - 1``)."""
        stats = self.obs_norm if self.norm_at is None else self.norm_at
        shaping = self.shaping if self.shaping_at is None else self.shaping_at
        return {
            "behaviour_actor": self.behaviour.get(iteration),
            "obs_norm": None if self.obs_norm is None else stats.clone().to_dict(),
            # the running state of task.cost_rule=auto, the same way
            "shaping": None if self.shaping is None else shaping.clone().to_dict(),
        }


def _state(iteration: int, frames: int, actor: nn.Module, critic: nn.Module,
           learner: graph.Learner, window: dict[str, deque], history: list, saved: DictConfig,
           feed: Collection) -> dict[str, Any]:  # fmt: skip
    """The checkpoint after ``iteration`` iterations (``frames``: of the completed ones; an
    interrupted iteration is redone)."""
    return {
        "iteration": iteration,
        "frames": frames,
        "loss": learner.loss.state_dict(),  # (with its value estimator's buffers)
        "actor": actor.state_dict(),
        "critic": critic.state_dict(),
        "optim": learner.optim.state_dict(),
        "rng": checkpoint.rng_state(),
        "window": {k: list(v) for k, v in window.items()},
        "history": history,
        "config": to_yaml(saved),
        **feed.state(iteration),
    }


def _row(it: int, frames: int, dt: float, t_collect: float, data: TensorDictBase,
         sums: dict[str, list], hook_stats: dict[str, float], learner: graph.Learner,
         window: dict[str, deque], run: RunConfig) -> dict[str, float]:  # fmt: skip
    """Iteration ``it``'s log row: the hooks' statistics, the entropy coefficient, the
    loss's scalars averaged over the updates, the throughput, the reward (and the shaping
    coefficient with ``task.cost_rule=auto``) and the episode window."""
    row = {f"train/{k}": v for k, v in hook_stats.items()}
    if learner.entropy_at is not None:
        row["train/entropy_coeff"] = float(learner.loss.entropy_coeff)
    row.update({f"train/{k}": total / n for k, (total, n) in sums.items()})
    row.update(
        {
            "iteration": it + 1,
            "frames": frames,
            "fps": run.frames_per_batch / dt,
            "fps_collect": run.frames_per_batch / max(t_collect, 1e-9),
            "train/reward": float(data["next", "reward"].mean()),
        }
    )
    if ("next", SHAPING_COEF) in data.keys(True):  # task.cost_rule=auto
        row["train/shaping_coef"] = float(data["next", SHAPING_COEF].mean())
    row.update(_window_metrics(window))
    return row


def _show(row: dict[str, float], logger: Any, bar: Any, run: RunConfig) -> None:
    """``row`` to the logger (every ``log_every`` iterations) and the progress bar."""
    if row["iteration"] % run.log_every == 0:
        for k, v in row.items():
            if k not in ("iteration", "frames") and math.isfinite(v):
                logger.log_scalar(k, v, step=row["frames"])
    bar.update(run.frames_per_batch)
    bar.set_postfix(
        fps=f"{row['fps']:.0f}",
        cvar=_shown(row.get("train/episode_cost_cvar0.1"), ".3g"),
        succ=_shown(row.get("train/success_rate"), ".2f"),
    )


def _progress_bar(run: RunConfig, start: int) -> Any:
    """The run's tqdm bar in frames (off with ``progress=false``)."""
    cfg = run.cfg
    return tqdm(
        total=run.iterations * run.frames_per_batch,
        initial=start * run.frames_per_batch,
        unit="frames",
        unit_scale=True,
        disable=not cfg.progress,
        desc=f"{cfg.method.name} {cfg.task.id}",
        dynamic_ncols=True,
    )


def train(cfg: DictConfig) -> TrainResult:
    """Train ``cfg.method`` on ``cfg.task``; see the module docstring.

    The recipe is resolved once (:func:`resolve`) and the graph built once; a bad recipe
    fails before the run folder is made. Checkpoints sit at the loop's edges: the resumed one
    (or the loop's seed) at the top, one per segment boundary and one at exit at the bottom.

    Raises:
        FileNotFoundError: ``resume`` names a folder without a checkpoint.
        NonFiniteLossError: a loss term became non-finite.
        RecipeError: an inconsistent recipe or a bad value (one line naming the key), or a
            ``resume`` folder whose checkpoint.pt is not a firl checkpoint.
    """
    run = resolve(cfg)
    cfg = run.cfg
    torch.set_num_threads(int(cfg.torch_threads))
    run_dir, ckpt = checkpoint.open_run(cfg)
    # --- the graph: modules (seeded), learner, run folder, logger, collector --------------
    checkpoint.seed_everything(run.seed)
    actor, critic, loss_module, advantage = graph.make_modules(cfg, run.seed)
    learner = graph.make_learner(cfg, loss_module, advantage, run.compile, run.iterations)
    hooks = batch_hooks(loss_module)
    saved = checkpoint.make_run_dir(cfg, run_dir)
    logger = graph.make_logger(cfg, run_dir, None if ckpt is None else int(ckpt["frames"]))
    obs_norm = graph.make_obs_norm(cfg)  # the shared observation statistics, or None
    shaping = graph.make_shaping_stats(cfg)  # the shared state of task.cost_rule=auto, or None
    total = run.iterations * run.frames_per_batch
    collector = graph.make_collector(cfg, actor, run.seed, total, obs_norm, shaping)
    # --- top edge: the resume checkpoint, or the loop's seed -----------------------------
    window = {k: deque(maxlen=WINDOW) for k in ("cost", "impact", "success", "fall")}
    start, frames, history = checkpoint.start_state(
        ckpt, loss_module, learner.optim, window, obs_norm, run.seed, shaping
    )
    feed = Collection(collector, actor, obs_norm, run, start, ckpt is not None, shaping)
    bar = _progress_bar(run, start)
    completed, failed, interrupted, done_frames, cpu_rows = start, False, False, frames, []

    def state(iteration: int) -> dict[str, Any]:
        return _state(iteration, done_frames, actor, critic, learner, window, history, saved, feed)

    stop = _DeferredInterrupt().__enter__()  # left in the finally below
    try:
        feed.begin(None if ckpt is None else ckpt.get("behaviour_actor"))
        for it in range(start, run.iterations):
            stop.check()  # Ctrl-C: stop here, after `completed` whole iterations
            t0, cpu0 = time.perf_counter(), time.process_time()
            data, cpu_collect = feed.collect(it, cpu0)  # (a segment boundary re-seeds)
            stop.check()  # (the weights are still those after `completed` iterations)
            frames += data.numel()
            for k, v in _episode_stats(data, run.fall_penalty).items():
                window[k].extend(v.tolist())
            t_collect = time.perf_counter() - t0
            sums, hook_stats = update(learner, hooks, data, it, run)
            feed.updated()
            dt = time.perf_counter() - t0
            row = _row(it, frames, dt, t_collect, data, sums, hook_stats, learner, window, run)
            cpu_rows.append({"learner": time.process_time() - cpu0, "collect": cpu_collect})
            history.append(row)
            _show(row, logger, bar, run)
            completed, done_frames = it + 1, frames
            if (it + 1) % run.every == 0:  # bottom edge: the segment's checkpoint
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
            if not failed:  # the exit's checkpoint and policy
                checkpoint.save_run(run_dir, state(completed))
        finally:
            stop.__exit__()
            collector.shutdown()
        exp = getattr(logger, "experiment", None)
        if hasattr(exp, "finish"):  # wandb
            exp.finish()
    obs_stats = None if obs_norm is None else obs_norm.clone()
    return TrainResult(run_dir, completed, done_frames, actor, critic, loss_module, history,
                       interrupted, cpu=cpu_rows, obs_norm=obs_stats)  # fmt: skip


# moved to firl_torchrl.recipes.speed / .checkpoint / .graph (one release of the old path, with a warning)
__getattr__ = moved(
    __name__,
    {
        "resolve_run_dir": "firl_torchrl.recipes.checkpoint",
        "linear_anneal": "firl_torchrl.recipes.graph",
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
