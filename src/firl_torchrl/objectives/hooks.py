r"""Per-batch hooks: how a loss asks the training loop to act on each collected batch.

The loop of :func:`~firl_torchrl.recipes.train.train` knows no method. A loss that needs
more than "value estimator, then minibatches" declares it by a method ``batch_hooks()``
returning :class:`BatchHook` objects. For each collected batch, in every PPO epoch, the
loop runs

1. the value estimator on the whole ``[*B, T]`` batch (the advantage is recomputed each
   epoch with the current critic);
2. ``hook.on_batch(batch, epoch)`` of every hook, in order, under ``torch.no_grad()``;
   a hook may edit the batch in place (e.g. the advantage) and returns its statistics;
3. the minibatch updates on the batch.

The statistics a hook returns (a mapping from names to numbers or one-element tensors,
empty when it has nothing to report) are logged once per iteration as ``train/<name>``;
a hook prefixes its names (CPPO's: ``cppo_lagrange``, ``cppo_eta``, ...). A loss without a
``batch_hooks`` method has no hooks.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> class ClipAdvantage:
    ...     "Clips the advantage at +-limit and reports how much was clipped."
    ...     def __init__(self, limit):
    ...         self.limit = limit
    ...     def on_batch(self, data, epoch):
    ...         adv = data["advantage"]
    ...         data["advantage"] = adv.clamp(-self.limit, self.limit)
    ...         return {"clip_adv_fraction": (adv.abs() > self.limit).float().mean()}
    >>> class MyLoss(torch.nn.Module):
    ...     def batch_hooks(self):
    ...         return (ClipAdvantage(1.0),)
    >>> data = TensorDict({"advantage": torch.tensor([[-2.0], [0.5]])}, [2])
    >>> (hook,) = batch_hooks(MyLoss())
    >>> isinstance(hook, BatchHook)
    True
    >>> stats = run_batch_hooks((hook,), data, epoch=0)
    >>> stats, data["advantage"].squeeze(-1)
    ({'clip_adv_fraction': 0.5}, tensor([-1.0000,  0.5000]))
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase

__all__ = ["BatchHook", "batch_hooks", "run_batch_hooks"]


@runtime_checkable
class BatchHook(Protocol):
    """Acts on each collected batch after the value estimator, before the minibatches.

    ``on_batch(data, epoch)`` gets the whole ``[*B, T]`` batch of the iteration (with the
    advantage of this epoch) and the 0-based PPO epoch; it may edit ``data`` in place and
    returns ``{name: number}`` statistics (possibly empty) for the log.
    """

    def on_batch(
        self, data: TensorDictBase, epoch: int
    ) -> Mapping[str, float | torch.Tensor] | None: ...


def batch_hooks(loss: torch.nn.Module) -> tuple[BatchHook, ...]:
    """The hooks ``loss`` declares (``loss.batch_hooks()``), or ``()`` when it declares none.

    Raises:
        TypeError: an entry has no ``on_batch`` method (the message names the loss and the
            entry).
    """
    declare = getattr(loss, "batch_hooks", None)
    if declare is None:
        return ()
    hooks = tuple(declare())
    for hook in hooks:
        if not isinstance(hook, BatchHook):
            raise TypeError(
                f"{type(loss).__name__}.batch_hooks() returned {hook!r}, which has no "
                "on_batch(data, epoch) method; return BatchHook objects "
                "(firl_torchrl.objectives.hooks.BatchHook)."
            )
    return hooks


def run_batch_hooks(
    hooks: Sequence[BatchHook], data: TensorDictBase, epoch: int
) -> dict[str, float]:
    """Run every hook on ``data`` (in order, without gradients); their statistics as floats."""
    stats: dict[str, float] = {}
    with torch.no_grad():
        for hook in hooks:
            for name, value in (hook.on_batch(data, epoch) or {}).items():
                stats[name] = float(value)
    return stats
