r"""Along-slope (or lateral) wind on a robot's root body: a steady force plus Ornstein-Uhlenbeck
gusts, shared by every MuJoCo task family (batched gym walkers, dm_control, Spot)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["Wind"]


class Wind:
    r"""Along-slope wind: a force on the root body, ``f_t = mean + gust * x_t``.

    ``x_t`` is a unit-variance Ornstein-Uhlenbeck process sampled exactly at the env step
    ``dt``: ``x_{t+dt} = rho x_t + sqrt(1 - rho^2) eps``, ``rho = exp(-dt / tau)``,
    ``eps ~ N(0, 1)``, ``x_0 ~ N(0, 1)``. The force acts along the uphill tangent ``t`` of
    the slope (``xfrc_applied[root, :3] = f t``): positive pushes the robot forward/uphill,
    negative is a headwind. Planar robots ignore a lateral force, so wind for them is along
    the slope (shared/DESIGN.md).

    Args:
        mean: mean force in newtons.
        gust: standard deviation of the gusts in newtons (``>= 0``; 0 = steady wind).
        tau: correlation time of the gusts in seconds (``> 0``).

    Examples:
        >>> from firl_torchrl.envs.wind import Wind
        >>> Wind.from_override(20.0)
        Wind(mean=20.0, gust=0.0, tau=0.5)
        >>> Wind.from_override({"mean": -10.0, "gust": 5.0})
        Wind(mean=-10.0, gust=5.0, tau=0.5)
    """

    FIELDS = ("mean", "gust", "tau")

    def __init__(self, mean: float = 0.0, gust: float = 0.0, tau: float = 0.5) -> None:
        for name, value in (("mean", mean), ("gust", gust), ("tau", tau)):
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"wind {name} must be a finite number, got {name}={value!r}")
        if gust < 0:
            raise ValueError(f"wind gust must be >= 0 (a standard deviation), got gust={gust}")
        if tau <= 0:
            raise ValueError(f"wind tau must be > 0 seconds, got tau={tau}")
        self.mean, self.gust, self.tau = float(mean), float(gust), float(tau)

    def __repr__(self) -> str:
        return f"Wind(mean={self.mean}, gust={self.gust}, tau={self.tau})"

    @classmethod
    def from_override(cls, wind: Any) -> Wind | None:
        """``None``/``0`` -> no wind; a number -> steady force; a mapping -> ``Wind(**mapping)``."""
        if wind is None or isinstance(wind, Wind):
            return wind
        if isinstance(wind, bool):
            raise TypeError(f"wind must be None, a force in N or a mapping, got wind={wind!r}")
        if isinstance(wind, (int, float)):
            return None if wind == 0 else cls(mean=float(wind))
        if isinstance(wind, Mapping):
            unknown = set(wind) - set(cls.FIELDS)
            if unknown:
                raise ValueError(
                    f"unknown wind field(s) {sorted(unknown)}; valid fields: {list(cls.FIELDS)}"
                )
            return cls(**wind)
        raise TypeError(
            f"wind must be None, a force in newtons, or a mapping with {list(cls.FIELDS)}; "
            f"got wind={wind!r}"
        )

    def initial(self, rng: np.random.Generator) -> float:
        """A stationary draw of the gust state ``x_0``."""
        return float(rng.standard_normal()) if self.gust > 0 else 0.0

    def advance(self, x: float, dt: float, rng: np.random.Generator) -> float:
        """One exact OU transition of the gust state over ``dt`` seconds."""
        if self.gust == 0:
            return 0.0
        rho = math.exp(-dt / self.tau)
        return rho * x + math.sqrt(1.0 - rho * rho) * float(rng.standard_normal())

    def force(self, x: float) -> float:
        """The along-slope force (N) at gust state ``x``."""
        return self.mean + self.gust * x
