r"""Aggregate metrics of evaluation episodes (pure torch; shared/DESIGN.md definitions).

Given ``E`` episodes (tensors ``[..., E]``):

* ``success_rate = mean(success)``, ``fall_rate = mean(fall)``;
* ``energy = mean(energy)`` (J per episode, falls included);
* ``energy_per_metre = sum(energy) / sum(distance)`` (J/m): the ratio of the totals, so a
  short fallen episode does not blow up the figure; ``NaN`` when ``sum(distance) <= 0`` (no
  forward progress, the ratio is undefined);
* ``episode_cost = finsler_cost + fall_penalty * fall`` (``finsler_cost`` = the episode's
  ``sum_t F_t dt``), ``cvar_cost = CVaR_alpha(episode_cost)`` and
  ``cvar_impact = CVaR_alpha(peak_contact_force)``, the mean of the worst ``alpha``-fraction
  (upper tail, :func:`firl_torchrl.risk.cvar`; exact, fractional atoms split).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from firl_torchrl.risk import check_alpha, cvar

__all__ = ["episode_cost", "energy_per_metre", "summarize_episodes"]


def episode_cost(
    finsler_cost: torch.Tensor, fall: torch.Tensor, fall_penalty: float
) -> torch.Tensor:
    """``finsler_cost + fall_penalty * fall``, elementwise (``fall`` bool or 0/1).

    Examples:
        >>> import torch
        >>> episode_cost(torch.tensor([1.0, 2.0]), torch.tensor([False, True]), 10.0)
        tensor([ 1., 12.])
    """
    _check_penalty(fall_penalty)
    return finsler_cost + fall_penalty * fall.to(finsler_cost.dtype)


def energy_per_metre(energy: torch.Tensor, distance: torch.Tensor) -> torch.Tensor:
    """``sum(energy) / sum(distance)`` over the last dim; ``NaN`` where the distance is ``<= 0``.

    Examples:
        >>> import torch
        >>> energy_per_metre(torch.tensor([10.0, 30.0]), torch.tensor([2.0, 6.0]))
        tensor(5.)
    """
    total_e, total_d = energy.sum(-1), distance.sum(-1)
    return torch.where(total_d > 0, total_e / total_d.clamp_min(1e-12), math.nan)


def _check_penalty(fall_penalty: float) -> None:
    if not (isinstance(fall_penalty, (int, float)) and math.isfinite(fall_penalty)):
        raise ValueError(f"fall_penalty must be a finite number, got {fall_penalty!r}.")
    if fall_penalty < 0:
        raise ValueError(
            f"fall_penalty must be >= 0 (it is a cost added to a fallen episode), got "
            f"fall_penalty={fall_penalty!r}."
        )


def summarize_episodes(episodes: TensorDict, fall_penalty: float, alpha: float = 0.1) -> TensorDict:
    """Aggregate a ``[..., E]`` TensorDict of episodes into ``[...]`` metrics.

    Args:
        episodes: entries ``success``, ``fall`` (bool), ``energy``, ``distance``,
            ``peak_contact_force``, ``finsler_cost``, ``length``, ``return`` (``[..., E]``).
        fall_penalty: cost added to a fallen episode (``>= 0``).
        alpha: CVaR level in ``(0, 1]``.

    Returns:
        TensorDict with batch ``episodes.batch_size[:-1]`` holding ``success_rate``,
        ``fall_rate``, ``energy``, ``distance``, ``energy_per_metre``, ``finsler_cost``,
        ``cvar_cost``, ``cvar_impact``, ``peak_contact_force``, ``length``, ``return``
        (means unless named otherwise) and ``episodes`` itself with ``cost`` added.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> eps = TensorDict({
        ...     "success": torch.tensor([True, True, False, True]),
        ...     "fall": torch.tensor([False, False, True, False]),
        ...     "energy": torch.tensor([4.0, 4.0, 2.0, 6.0]),
        ...     "distance": torch.tensor([2.0, 2.0, 0.0, 4.0]),
        ...     "peak_contact_force": torch.tensor([10.0, 10.0, 50.0, 10.0]),
        ...     "finsler_cost": torch.tensor([1.0, 1.0, 0.5, 2.0]),
        ...     "length": torch.tensor([10, 10, 3, 12]),
        ...     "return": torch.tensor([1.0, 1.0, 0.0, 1.0]),
        ... }, [4])
        >>> m = summarize_episodes(eps, fall_penalty=10.0, alpha=0.25)
        >>> m["success_rate"].item(), m["energy_per_metre"].item(), m["cvar_cost"].item()
        (0.75, 2.0, 10.5)
    """
    _check_penalty(fall_penalty)
    a = check_alpha(alpha)
    if episodes.batch_dims == 0 or episodes.batch_size[-1] == 0:
        raise ValueError(
            f"episodes must have a non-empty last (episode) dimension, got batch size "
            f"{tuple(episodes.batch_size)}."
        )
    f32 = torch.float32
    success = episodes["success"].to(f32)
    fall = episodes["fall"]
    energy = episodes["energy"].to(f32)
    distance = episodes["distance"].to(f32)
    peak = episodes["peak_contact_force"].to(f32)
    fin = episodes["finsler_cost"].to(f32)
    cost = episode_cost(fin, fall, fall_penalty)
    episodes = episodes.clone(False)
    episodes.set("cost", cost)
    return TensorDict(
        {
            "success_rate": success.mean(-1),
            "fall_rate": fall.to(f32).mean(-1),
            "energy": energy.mean(-1),
            "distance": distance.mean(-1),
            "energy_per_metre": energy_per_metre(energy, distance),
            "finsler_cost": fin.mean(-1),
            "cvar_cost": cvar(cost, a, tail="upper"),
            "cvar_impact": cvar(peak, a, tail="upper"),
            "peak_contact_force": peak.mean(-1),
            "length": episodes["length"].to(f32).mean(-1),
            "return": episodes["return"].to(f32).mean(-1),
            "episodes": episodes,
        },
        batch_size=episodes.batch_size[:-1],
    )
