r"""The layout of DirectionalTerrain: its height field, slip disc, goal and physical constants.

:class:`DirectionalLayout` is the pure description of the task that two rooms read: the env
(:class:`~firl_torchrl.envs.directional.DirectionalTerrain`) simulates it and the lattice model
(:func:`~firl_torchrl.exact.directional_lattice.directional_lattice`) solves it exactly. Both
import it from here, so the exact solver never imports an env. The height field is

.. math::

    h(y) = g_0\, y + (g_1 - g_0)\, w\, \mathrm{softplus}\big((y - y_s)/w\big),
    \qquad h'(y) = g_0 + (g_1 - g_0)\, \sigma\big((y - y_s)/w\big),

with ``g0 = tan(slope_deg)``, ``g1 = tan(steep_deg)``, ``y_s = steep_y`` and
``w = steep_width`` (the env's module docstring: the dynamics and every key). Pure torch and
the standard library: no TorchRL, no tensordict.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import torch

__all__ = ["DirectionalLayout", "xy_pair"]


def xy_pair(name: str, value: float | Sequence[float], default_y: bool) -> tuple[float, float]:
    """A finite ``(x, y)`` pair from a pair or a number (a number ``v`` is ``(0, v)`` when
    ``default_y``, else ``(v, v)``).

    Raises:
        ValueError, TypeError: not a number nor a finite pair; the message names ``name``.

    Examples:
        >>> xy_pair("wind", 2.0, default_y=True), xy_pair("x_range", (-1, 3), default_y=False)
        ((0.0, 2.0), (-1.0, 3.0))
    """
    if isinstance(value, (int, float)):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {name}={value!r}.")
        return (0.0, value) if default_y else (value, value)
    try:
        pair = tuple(float(v) for v in value)
    except TypeError:
        raise TypeError(f"{name} must be a number or a pair of numbers, got {value!r}.") from None
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
        raise ValueError(f"{name} must be a finite pair (x, y), got {name}={value!r}.")
    return pair


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {name}={value!r}.")
    return float(value)


#: (field, zero allowed) of the layout's positive numbers, checked in this order
_POSITIVE = (
    ("normal_noise_deg", True),
    ("steep_width", False),
    ("slip_radius", True),
    ("start_noise", True),
    ("goal_radius", False),
    ("gust_std", True),
    ("gust_tau", False),
    ("mass", False),
    ("max_force", False),
    ("drag", True),
    ("turn_rate", True),
    ("impact_time", False),
    ("dt", False),
    ("ctrl_cost_weight", True),
)
#: the pair-valued fields (name, a number is ``(0, v)``)
_PAIRS = (("wind", True), ("slip_center", False), ("start", False), ("goal", False))


@dataclass(frozen=True)
class DirectionalLayout:
    r"""DirectionalTerrain's terrain, hazards, goal, physics and reward constants, checked.

    The fields are DirectionalTerrain's arguments of the same names, with the same defaults
    (the env's docstring says what each means); construction checks them with the env's
    messages, turns the pairs into float tuples and the numbers into floats.

    Examples:
        >>> from firl_torchrl.geometry.terrain import DirectionalLayout
        >>> layout = DirectionalLayout(wind=1.0)
        >>> layout.wind, layout.goal, round(float(layout.gradient(torch.tensor(0.0))[0]), 4)
        ((0.0, 1.0), (8.0, 0.0), 0.2126)
    """

    slope_deg: float = 12.0
    wind: float | Sequence[float] = 0.5
    normal_noise_deg: float = 0.0
    steep_deg: float = 26.0
    steep_y: float = 1.2
    steep_width: float = 0.15
    slip_center: Sequence[float] = (4.0, 0.0)
    slip_radius: float = 1.0
    slip_prob: float = 0.01
    start: Sequence[float] = (0.0, 0.0)
    goal: Sequence[float] = (8.0, 0.0)
    start_noise: float = 0.25
    goal_radius: float = 0.4
    gust_std: float = 0.5
    gust_tau: float = 1.0
    mass: float = 1.0
    max_force: float = 6.0
    drag: float = 2.0
    turn_rate: float = 4.0
    impact_time: float = 0.02
    dt: float = 0.05
    horizon: int = 200
    progress_weight: float = 1.0
    ctrl_cost_weight: float = 0.01
    goal_bonus: float = 1.0

    def __post_init__(self) -> None:
        slope, steep = self.slope_deg, self.steep_deg
        if not (isinstance(slope, (int, float)) and 0.0 <= slope < 60.0):
            raise ValueError(f"slope_deg must lie in [0, 60) degrees, got slope_deg={slope!r}.")
        if not (isinstance(steep, (int, float)) and slope <= steep < 80.0):
            raise ValueError(
                f"steep_deg must lie in [slope_deg, 80) = [{slope}, 80) degrees, got "
                f"steep_deg={steep!r}; use steep_deg=slope_deg for a uniform slope."
            )
        if not (isinstance(self.slip_prob, (int, float)) and 0.0 <= self.slip_prob <= 1.0):
            raise ValueError(f"slip_prob must lie in [0, 1], got slip_prob={self.slip_prob!r}.")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"horizon must be an int >= 1, got horizon={self.horizon!r}.")
        clean = {name: _positive(name, getattr(self, name), zero) for name, zero in _POSITIVE}
        clean.update({name: xy_pair(name, getattr(self, name), y) for name, y in _PAIRS})
        for name in ("slope_deg", "steep_deg", "steep_y", "slip_prob", "progress_weight"):
            clean[name] = float(getattr(self, name))
        clean["goal_bonus"] = float(self.goal_bonus)
        for name, value in clean.items():
            object.__setattr__(self, name, value)

    def replace(self, **changes) -> DirectionalLayout:
        """A copy with ``changes`` (checked again)."""
        return dataclasses.replace(self, **changes)

    @cached_property
    def grades(self) -> tuple[float, float]:
        """``(g0, g1) = (tan(slope_deg), tan(steep_deg))``: the base and the steep grade."""
        return math.tan(math.radians(self.slope_deg)), math.tan(math.radians(self.steep_deg))

    def height(self, y: torch.Tensor) -> torch.Tensor:
        """Terrain height ``h(y)`` (m), any shape."""
        (g0, g1), w = self.grades, self.steep_width
        return g0 * y + (g1 - g0) * w * torch.nn.functional.softplus((y - self.steep_y) / w)

    def gradient(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(h'(y), h''(y))``, any shape."""
        g0, g1 = self.grades
        s = torch.sigmoid((y - self.steep_y) / self.steep_width)
        return g0 + (g1 - g0) * s, ((g1 - g0) / self.steep_width) * s * (1.0 - s)

    def slope_angle(self, y: torch.Tensor) -> torch.Tensor:
        """Local slope angle ``atan(h'(y))`` (radians), any shape."""
        return torch.atan(self.gradient(y)[0])
