r"""Checkpoints of a training run: save, load, resume, and the global RNG state.

A checkpoint (:data:`CHECKPOINT` in the run folder) holds what
:func:`~firl_torchrl.recipes.train.train` needs to continue bit for bit: the iteration and
frames, the loss module's, actor's, critic's and optimiser's state, the RNG states
(:func:`rng_state`), the episode window and the history. :func:`save_checkpoint` writes it
atomically: ``torch.save`` to a temporary file in the run folder, ``fsync``, then
``os.replace`` onto ``checkpoint.pt``; a crash during the write leaves the previous
checkpoint untouched. :func:`load_resume_checkpoint` reads it for ``resume=<run dir>`` and
:func:`load_resume_state` puts it back into the modules, the optimiser, the window and the
RNGs.

Beside it every run writes its **policy** (:data:`POLICY`, :func:`save_policy`): the final actor,
the observation statistics (``task.obs_norm``) and the config, a few tens of kB, which
``firl evaluate checkpoint=<folder>`` loads where no ``checkpoint.pt`` is (the reproduction
grids commit it, not the checkpoint). It evaluates; it does not resume.
"""

from __future__ import annotations

import os
import random
import tempfile
from collections import deque
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from torch import nn

from firl_torchrl.recipes.config import RecipeError, to_yaml

__all__ = [
    "CHECKPOINT",
    "ESTIMATOR_PREFIX",
    "POLICY",
    "load_checkpoint",
    "load_resume_checkpoint",
    "load_resume_state",
    "make_run_dir",
    "open_run",
    "resolve_run_dir",
    "rng_state",
    "save_checkpoint",
    "save_policy",
    "save_run",
    "seed_everything",
    "set_rng_state",
    "start_state",
]

#: file name of the latest checkpoint in a run folder
CHECKPOINT = "checkpoint.pt"
#: file name of the run's policy (actor, observation statistics, config): evaluation only
POLICY = "policy.pt"
#: what every checkpoint of :func:`~firl_torchrl.recipes.train.train` holds
_CHECKPOINT_KEYS = ("iteration",)
#: the entries of a checkpoint that :data:`POLICY` keeps
_POLICY_KEYS = ("iteration", "frames", "actor", "obs_norm", "config")


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_state() -> dict[str, Any]:
    """The global RNG states (Python, NumPy, torch), for a checkpoint."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore :func:`rng_state`."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically (temp file in the same folder, fsync, replace).

    Examples:
        >>> import tempfile, torch
        >>> from pathlib import Path
        >>> d = Path(tempfile.mkdtemp())
        >>> p = save_checkpoint(d / "checkpoint.pt", {"iteration": 3})
        >>> load_checkpoint(d)["iteration"], sorted(x.name for x in d.iterdir())
        (3, ['checkpoint.pt'])
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(state, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_policy(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write the evaluation part of a checkpoint ``state`` (:data:`_POLICY_KEYS`: the actor,
    the observation statistics, the config) to ``path`` atomically, marked
    ``"kind": "policy"``."""
    return save_checkpoint(
        path, {"kind": "policy", **{k: state[k] for k in _POLICY_KEYS if k in state}}
    )


def save_run(run_dir: str | os.PathLike, state: dict[str, Any]) -> None:
    """The exit of a run: ``state`` as ``<run_dir>/checkpoint.pt`` (:func:`save_checkpoint`)
    and its policy as ``<run_dir>/policy.pt`` (:func:`save_policy`)."""
    save_checkpoint(Path(run_dir) / CHECKPOINT, state)
    save_policy(Path(run_dir) / POLICY, state)


def load_checkpoint(run_dir: str | os.PathLike) -> dict[str, Any]:
    """Load ``<run_dir>/checkpoint.pt`` (or a checkpoint file itself); a folder without one
    but with its :data:`POLICY` gives that (an evaluation-only checkpoint, ``"kind":
    "policy"``).

    Raises:
        FileNotFoundError: no such file, or a folder without a checkpoint (the message says
            which file was expected).
        RecipeError: the file is not a firl checkpoint (not a torch file, truncated, empty,
            or a torch file without the keys :func:`~firl_torchrl.recipes.train.train` writes).
    """
    p = Path(run_dir)
    if p.is_dir():
        p = (
            p / CHECKPOINT
            if (p / CHECKPOINT).is_file() or not (p / POLICY).is_file()
            else p / POLICY
        )
    if not p.is_file():
        if p.parent == Path(run_dir):  # a folder without checkpoint.pt
            raise FileNotFoundError(
                f"no checkpoint in {str(run_dir)!r}: expected {str(p)!r}. A run folder gets its "
                "checkpoint.pt after its first checkpoint interval or at exit."
            )
        raise FileNotFoundError(
            f"{str(p)!r} does not exist: give a firl run folder or its {CHECKPOINT}."
        )
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as err:  # UnpicklingError, EOFError, RuntimeError (zip), ...
        reason = str(err).splitlines()[0] if str(err) else "empty or truncated"
        raise RecipeError(
            f"{str(p)!r} is not a firl checkpoint ({type(err).__name__}: {reason}); give the "
            f"{CHECKPOINT} that firl train writes in a run folder."
        ) from None
    missing = (
        [k for k in _CHECKPOINT_KEYS if k not in ckpt] if isinstance(ckpt, dict) else ["a dict"]
    )
    if missing:
        raise RecipeError(
            f"{str(p)!r} is not a firl checkpoint (it lacks {missing}); give the "
            f"{CHECKPOINT} that firl train writes in a run folder."
        )
    return ckpt


def load_resume_checkpoint(run_dir: str | os.PathLike) -> dict[str, Any]:
    """:func:`load_checkpoint` for ``resume=<run_dir>``: its errors name the ``resume`` value.

    Raises:
        FileNotFoundError: no checkpoint there (the message says to start a new run).
        RecipeError: the file is not a firl checkpoint.
    """
    try:
        ckpt = load_checkpoint(run_dir)
    except FileNotFoundError as err:
        raise FileNotFoundError(
            f"resume={run_dir}: {err} Start a new run instead of resuming."
        ) from None
    except RecipeError as err:
        raise RecipeError(f"resume={run_dir}: {err}") from None
    if ckpt.get("kind") == "policy":
        raise RecipeError(
            f"resume={run_dir}: the folder holds only its {POLICY} (the final actor, for "
            f"evaluation), not the {CHECKPOINT} a resume needs; start a new run instead."
        )
    return ckpt


#: where a TorchRL loss's state_dict holds its value estimator's
ESTIMATOR_PREFIX = "_value_estimator."


def load_resume_state(
    ckpt: dict[str, Any],
    loss_module: nn.Module,
    optim: torch.optim.Optimizer,
    window: dict[str, deque],
) -> tuple[int, int, list[dict[str, float]]]:
    """Load a checkpoint into the modules, the optimiser, the episode window and the RNGs.

    The loss's state holds its own value estimator's (TorchRL's ``_value_estimator.*``); a
    checkpoint from before the estimator was the loss's holds it apart, as ``"estimator"``
    (and one from before 2026-12-25 not at all: the estimator stays as built).

    Returns ``(iteration, frames, history)`` of the checkpoint.
    """
    state = dict(ckpt["loss"])
    estimator = getattr(loss_module, "_value_estimator", None)
    if estimator is not None and not any(k.startswith(ESTIMATOR_PREFIX) for k in state):
        saved = ckpt.get("estimator", estimator.state_dict())
        state.update({ESTIMATOR_PREFIX + k: v for k, v in saved.items()})
    loss_module.load_state_dict(state)
    optim.load_state_dict(ckpt["optim"])
    for k, v in ckpt["window"].items():
        window[k].extend(v)
    set_rng_state(ckpt["rng"])
    return ckpt["iteration"], ckpt["frames"], list(ckpt["history"])


def resolve_run_dir(cfg: DictConfig) -> Path:
    """``cfg.run_dir`` or ``<runs_root>/<method>-<task>-seed<seed>-<timestamp>``."""
    if cfg.run_dir:
        return Path(cfg.run_dir)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    task = str(cfg.task.id).replace("/", "_")
    return Path(cfg.runs_root) / f"{cfg.method.name}-{task}-seed{cfg.seed}-{stamp}"


def open_run(cfg: DictConfig) -> tuple[Path, dict[str, Any] | None]:
    """The run folder of ``cfg`` and, with ``resume=<run dir>``, its checkpoint.

    ``(Path(cfg.resume), load_resume_checkpoint(cfg.resume))`` when resuming, else
    ``(resolve_run_dir(cfg), None)``; nothing is created here.
    """
    if cfg.resume:
        return Path(cfg.resume), load_resume_checkpoint(cfg.resume)
    return resolve_run_dir(cfg), None


def make_run_dir(cfg: DictConfig, run_dir: Path) -> DictConfig:
    """Create the run folder and write its ``config.yaml``: ``cfg`` as this run used it
    (``resume=null``, ``run_dir`` the folder), which is returned (every checkpoint holds it).

    Raises:
        RecipeError: the folder cannot be created (one line naming the key to change).
    """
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
    return saved


def start_state(
    ckpt: dict[str, Any] | None,
    loss_module: nn.Module,
    optim: torch.optim.Optimizer,
    window: dict[str, deque],
    obs_norm: TensorDictBase | None,
    seed: int,
    shaping: TensorDictBase | None = None,
) -> tuple[int, int, list[dict[str, float]]]:
    """The training loop's top edge: a resumed run's checkpoint ``ckpt`` loaded
    (:func:`load_resume_state`; the observation statistics and the shaping's running state
    in place, since the collector's envs share them), or a new run's RNGs seeded with
    ``seed + 1``.

    Returns ``(iteration, frames, history)`` to start from (``(0, 0, [])`` for a new run).
    """
    if ckpt is None:
        seed_everything(seed + 1)
        return 0, 0, []
    start = load_resume_state(ckpt, loss_module, optim, window)
    if obs_norm is not None:
        obs_norm.update_(TensorDict(ckpt["obs_norm"], []))
    if shaping is not None and ckpt.get("shaping") is not None:  # (task.cost_rule=auto)
        shaping.update_(TensorDict(ckpt["shaping"], []))
    return start
