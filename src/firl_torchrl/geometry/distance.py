r"""The induced path cost ``d_F`` on a 2-D height map: a lattice quasi-metric with tacking.

A walker on the terrain ``z = h(x, y)`` moves with 3-D displacement ``d = (dx, dy, dz)``,
horizontal length ``l = ||(dx, dy)||`` and climb ``dz``. Its local cost is

.. math::

    F(d) = w_e \lVert d \rVert
         + w_d \big(\beta + \kappa\, [dz]_+ / l\big)\, [dz]_+ ,

the energy term (3-D length, :func:`~firl_torchrl.geometry.energy_cost` with ``M = I``) plus
a drift term (:func:`~firl_torchrl.geometry.drift_cost` with the against-gravity direction
``up = e_z``) whose scale grows with the **path's** grade ``g = dz / l``:
``beta(g) = beta + kappa [g]_+`` (``kappa`` = ``grade_gain``). Per unit horizontal distance,
climbing at grade ``g`` costs ``f(g) = w_e sqrt(1 + g^2) + w_d (beta g + kappa g^2)``:
steep direct climbing is super-linearly dearer than climbing at a gentle grade. ``beta`` may
also vary over the map (a ``[H, W]`` tensor, e.g. from
:class:`~firl_torchrl.geometry.SlopeBeta` evaluated on the terrain normals).

Properties of ``F`` (checked in tests/test_distance.py):

* positively 1-homogeneous, ``F(t d) = t F(d)`` for ``t >= 0`` (``g`` is 0-homogeneous);
  non-negative, zero only at ``d = 0`` when ``w_e > 0``;
* asymmetric: ``F(d) - F(-d) = w_d beta dz`` when ``kappa = 0``, so with a constant
  ``beta`` every path costs its reverse plus ``w_d beta`` times its net climb, and on any
  terrain ``d_F(x, y) - d_F(y, x) = w_d beta (h(y) - h(x))``: uphill costs more;
* for ``kappa = 0`` it is convex (a norm plus the positive part of a linear form): a genuine
  (Randers-type) Finsler norm, like :func:`~firl_torchrl.geometry.finsler_cost`;
* for ``kappa > 0`` it is **not** convex in steep uphill directions. On a plane of slope
  ``s`` a zig-zag at grade ``g`` costs ``s f(g) / g`` per unit of horizontal uphill
  progress, which is minimal at the critical grade ``g*`` solving
  ``g*^2 sqrt(1 + g*^2) = w_e / (w_d kappa)``; when ``s > g*`` two traverses
  ``d1, d2`` at grade ``g*`` beat the direct climb ``d1 + d2``:
  ``F(d1) + F(d2) < F(d1 + d2)``.

The last point is not a defect but the point of the construction. For *any* convex,
translation-invariant ``F`` the straight segment is a cheapest path on a uniform slope
(``int F(gamma') >= F(int gamma')``, Jensen), so no convex Finsler norm can make a path tack;
tacking is exactly how paths realise the convex envelope ``F**`` of a non-convex local cost
(relaxation in the calculus of variations: the minimising sequences oscillate). This is the
switchback regime of Rowe & Ross (1990), "Optimal grid-free path planning across arbitrarily
contoured terrain with anisotropic friction and gravity effects", IEEE Trans. Robotics and
Automation 6(5): headings steeper than a critical angle are replaced by zig-zags along the
two critical headings. ``d_F`` itself, the infimum over lattice paths of the summed edge
costs, is always a quasi-metric: ``d_F(x, x) = 0``, ``d_F >= 0``, triangle inequality, no
symmetry; on a uniform slope it approximates the (true Finsler) norm ``F**(y - x)``.

No lateral (side-slip) term: :func:`~firl_torchrl.geometry.friction_cost` measures velocity
lateral to the body *heading*, a state the lattice walker does not have (its heading is its
direction of motion, so ``v_perp = 0``).

Lattice: cell ``(i, j)`` (row, column) of ``height[H, W]`` sits at ``(x, y) = (j, i) *
cell_size``. Edges join each cell to its 8 neighbours and, for ``connectivity=16``, the 8
knight moves ``(+-1, +-2), (+-2, +-1)``. An edge's cost integrates ``F`` along the straight
segment between the two cells: the segment is cut into ``samples`` pieces, the terrain is
read at their end points by bilinear interpolation, and ``F`` of each piece's 3-D
displacement is summed (``F`` is 1-homogeneous, so this is the Riemann sum of
``int F(gamma(t), gamma'(t)) dt``; exact on planar terrain). Shortest paths use Dijkstra
(a binary heap over the edge list).
"""

from __future__ import annotations

import heapq
import math
from typing import NamedTuple

import numpy as np
import torch

from firl_torchrl.geometry.cost import check_finite, drift_cost, energy_cost, motion_grade

__all__ = [
    "LatticeDistance",
    "critical_grade",
    "finsler_distance",
    "lattice_edge_costs",
    "lattice_offsets",
    "terrain_finsler_cost",
]

_KING = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
_KNIGHT = [(-2, -1), (-2, 1), (-1, -2), (-1, 2), (1, -2), (1, 2), (2, -1), (2, 1)]


def lattice_offsets(connectivity: int = 16, reach: int = 1) -> list[tuple[int, int]]:
    """The ``(d_row, d_col)`` moves of the 8- or 16-connected lattice.

    With ``reach = R > 1`` (``connectivity`` must then be 8): every move of Chebyshev length
    ``1 <= max(|d_row|, |d_col|) <= R``, ``(2R + 1)^2 - 1`` of them (the king moves first,
    in their order, then the longer ones by length). In a lattice whose moves all last the
    same time, these are moves at ``1, ..., R`` times the one-cell speed per axis: a choice
    of speed as well as of direction.

    Examples:
        >>> len(lattice_offsets(8)), len(lattice_offsets(16)), len(lattice_offsets(8, reach=3))
        (8, 16, 48)
    """
    if isinstance(reach, bool) or not isinstance(reach, int) or reach < 1:
        raise ValueError(f"reach must be an int >= 1 (cells per move), got reach={reach!r}.")
    if reach > 1:
        if connectivity != 8:
            raise ValueError(
                f"reach={reach} takes every move of up to {reach} cells per axis (the knight "
                f"moves among them); set connectivity=8, got connectivity={connectivity!r}."
            )
        longer = sorted(
            (
                (i, j)
                for i in range(-reach, reach + 1)
                for j in range(-reach, reach + 1)
                if max(abs(i), abs(j)) >= 2
            ),
            key=lambda o: (max(abs(o[0]), abs(o[1])), o),
        )
        return list(_KING) + longer
    if connectivity == 8:
        return list(_KING)
    if connectivity == 16:
        return _KING + _KNIGHT
    raise ValueError(
        f"connectivity must be 8 (neighbours) or 16 (neighbours + knight moves), got "
        f"connectivity={connectivity!r}."
    )


def _check_nonneg(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a non-negative number, got {value!r}.") from None
    if not math.isfinite(v) or v < 0:
        raise ValueError(
            f"{name} must be finite and non-negative (F must stay non-negative and "
            f"1-homogeneous), got {name}={value!r}. Use 0 to switch the term off."
        )
    return v


def terrain_finsler_cost(
    displacement: torch.Tensor,
    beta: float | torch.Tensor = 1.0,
    grade_gain: float = 0.0,
    w_energy: float = 1.0,
    w_drift: float = 1.0,
) -> torch.Tensor:
    r"""Local terrain cost ``F(d) = w_e ||d|| + w_d (beta + kappa [dz]_+ / l) [dz]_+``.

    ``d = (dx, dy, dz)`` is a 3-D displacement (or velocity), ``l = ||(dx, dy)||`` its
    horizontal length and ``kappa = grade_gain``. Built from
    :func:`~firl_torchrl.geometry.energy_cost` (``M = I``) and
    :func:`~firl_torchrl.geometry.drift_cost` (``up = e_z``, grade-dependent ``beta``).
    Positively 1-homogeneous; convex iff ``grade_gain == 0`` (see the module docstring). A
    vertical climb (``l = 0 < dz``) costs ``inf`` when ``grade_gain > 0``.

    Args:
        displacement: ``[..., 3]``.
        beta: drift scale per unit climb, number or ``[...]`` tensor (non-negative).
        grade_gain: ``kappa >= 0``, extra drift scale per unit of the path's grade.
        w_energy, w_drift: non-negative term weights.

    Returns:
        ``[...]`` tensor.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry.distance import terrain_finsler_cost
        >>> d = torch.tensor([[3.0, 0.0, 4.0], [3.0, 0.0, -4.0]])
        >>> terrain_finsler_cost(d, beta=1.0)  # 5 + 4 uphill, 5 downhill
        tensor([9., 5.])
        >>> terrain_finsler_cost(d, beta=1.0, grade_gain=3.0)  # + 3 * (4/3) * 4
        tensor([25.,  5.])
    """
    up = displacement.new_tensor([0.0, 0.0, 1.0])
    if grade_gain:  # the grade of the motion: geometry.cost.motion_grade, as in finsler_cost
        beta = beta + grade_gain * motion_grade(displacement)
    return w_energy * energy_cost(displacement) + w_drift * drift_cost(displacement, up, beta)


def critical_grade(grade_gain: float, w_energy: float = 1.0, w_drift: float = 1.0) -> float:
    r"""The switchback grade ``g*``: ``g*^2 sqrt(1 + g*^2) = w_e / (w_d kappa)``.

    On a uniform slope steeper than ``g*`` the cheapest way up zig-zags at grade ``g*``;
    below it the direct line is cheapest. ``inf`` when ``w_d * kappa == 0`` (never tack).

    Examples:
        >>> from firl_torchrl.geometry.distance import critical_grade
        >>> round(critical_grade(4.0), 4)
        0.4752
    """
    kappa = _check_nonneg("grade_gain", grade_gain) * _check_nonneg("w_drift", w_drift)
    if kappa == 0:
        return math.inf
    rhs = _check_nonneg("w_energy", w_energy) / kappa
    lo, hi = 0.0, max(1.0, math.sqrt(rhs) + 1.0)
    for _ in range(200):  # g^2 sqrt(1 + g^2) is increasing in g >= 0
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * mid * math.sqrt(1 + mid * mid) < rhs else (lo, mid)
    return 0.5 * (lo + hi)


def _bilinear(field: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """Bilinear interpolation of ``field[H, W]`` at fractional (row, col) inside the grid."""
    H, W = field.shape
    r0 = rows.floor().clamp(0, H - 1)
    c0 = cols.floor().clamp(0, W - 1)
    fr, fc = rows - r0, cols - c0
    r0, c0 = r0.long(), c0.long()
    r1, c1 = (r0 + 1).clamp(max=H - 1), (c0 + 1).clamp(max=W - 1)
    f = field
    top = f[r0, c0] * (1 - fc) + f[r0, c1] * fc
    bottom = f[r1, c0] * (1 - fc) + f[r1, c1] * fc
    return top * (1 - fr) + bottom * fr


def _check_inputs(height, cell_size, beta, samples):
    if not isinstance(height, torch.Tensor):
        height = torch.as_tensor(np.asarray(height, dtype=np.float64))
    if height.ndim != 2 or min(height.shape) < 1:
        raise ValueError(
            f"height must be a 2-D height map [H, W], got shape {tuple(height.shape)}."
        )
    height = height.to(torch.float64)
    check_finite("height", height)
    try:
        cs = float(cell_size)
    except (TypeError, ValueError):
        raise ValueError(f"cell_size must be a positive number, got {cell_size!r}.") from None
    if not (math.isfinite(cs) and cs > 0):
        raise ValueError(
            f"cell_size must be a positive finite number (the grid spacing, in the units of "
            f"height), got cell_size={cell_size!r}."
        )
    if isinstance(beta, torch.Tensor) and beta.ndim > 0:
        if beta.shape != height.shape:
            raise ValueError(
                f"beta must be a number or a map of the height's shape {tuple(height.shape)}, "
                f"got shape {tuple(beta.shape)}."
            )
        beta = beta.to(torch.float64)
        if not torch.isfinite(beta).all() or (beta < 0).any():
            raise ValueError("beta must be finite and non-negative everywhere.")
    else:
        beta = _check_nonneg("beta", beta)
    if not (isinstance(samples, int) and samples >= 1):
        raise ValueError(f"samples must be a positive int (pieces per edge), got {samples!r}.")
    return height, cs, beta


def lattice_edge_costs(
    height: torch.Tensor,
    cell_size: float = 1.0,
    *,
    beta: float | torch.Tensor = 1.0,
    grade_gain: float = 0.0,
    w_energy: float = 1.0,
    w_drift: float = 1.0,
    connectivity: int = 16,
    samples: int = 4,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Directed edges of the lattice and their costs ``int F`` along each straight edge.

    Args: as :func:`finsler_distance`.

    Returns:
        ``(src [E] long, dst [E] long, cost [E] float64)`` with cells flattened row-major
        (``index = row * W + col``).
    """
    height, cs, beta = _check_inputs(height, cell_size, beta, samples)
    grade_gain = _check_nonneg("grade_gain", grade_gain)
    w_energy = _check_nonneg("w_energy", w_energy)
    w_drift = _check_nonneg("w_drift", w_drift)
    H, W = height.shape
    t = torch.linspace(0.0, 1.0, samples + 1, dtype=torch.float64)
    t_mid = 0.5 * (t[1:] + t[:-1])
    srcs, dsts, costs = [], [], []
    for di, dj in lattice_offsets(connectivity):
        i0, i1 = max(0, -di), H - max(0, di)
        j0, j1 = max(0, -dj), W - max(0, dj)
        if i1 <= i0 or j1 <= j0:
            continue
        ii, jj = torch.meshgrid(
            torch.arange(i0, i1, dtype=torch.float64),
            torch.arange(j0, j1, dtype=torch.float64),
            indexing="ij",
        )
        rows = ii[..., None] + di * t  # [h, w, samples + 1]
        cols = jj[..., None] + dj * t
        z = _bilinear(height, rows, cols)
        dz = z[..., 1:] - z[..., :-1]
        step = torch.tensor([dj * cs, di * cs], dtype=torch.float64) / samples
        disp = torch.cat([step.expand(*dz.shape, 2), dz[..., None]], dim=-1)
        if isinstance(beta, torch.Tensor):
            b = _bilinear(beta, ii[..., None] + di * t_mid, jj[..., None] + dj * t_mid)
        else:
            b = beta
        cost = terrain_finsler_cost(disp, b, grade_gain, w_energy, w_drift).sum(-1)
        src = (ii.long() * W + jj.long()).reshape(-1)
        srcs.append(src)
        dsts.append(src + di * W + dj)
        costs.append(cost.reshape(-1))
    if not srcs:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty.clone(), torch.zeros(0, dtype=torch.float64)
    return torch.cat(srcs), torch.cat(dsts), torch.cat(costs)


class LatticeDistance(NamedTuple):
    """What :func:`finsler_distance` returns.

    Attributes:
        distance: ``[H, W]`` float64, ``d_F(source, cell)``.
        path: the cheapest path ``[(row, col), ...]`` from ``source`` to ``target`` (both
            included), or ``None`` when no target was given.
        predecessor: ``[H, W]`` long, the previous cell (flat index) on a cheapest path from
            the source; ``-1`` at the source.
    """

    distance: torch.Tensor
    path: list[tuple[int, int]] | None
    predecessor: torch.Tensor


def _check_cell(name: str, cell, H: int, W: int) -> tuple[int, int]:
    try:
        r, c = (int(x) for x in cell)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (row, col) pair, got {cell!r}.") from None
    if not (0 <= r < H and 0 <= c < W):
        raise ValueError(f"{name}={cell!r} lies outside the {H}x{W} height map.")
    return r, c


def _dijkstra(num_nodes: int, src, dst, cost, source: int):
    order = np.argsort(src, kind="stable")
    dst_sorted = dst[order].tolist()
    cost_sorted = cost[order].tolist()
    indptr = np.searchsorted(src[order], np.arange(num_nodes + 1)).tolist()
    dist = [math.inf] * num_nodes
    pred = [-1] * num_nodes
    dist[source] = 0.0
    heap = [(0.0, source)]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        d, u = pop(heap)
        if d > dist[u]:
            continue
        for e in range(indptr[u], indptr[u + 1]):
            v = dst_sorted[e]
            nd = d + cost_sorted[e]
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = u
                push(heap, (nd, v))
    return dist, pred


def finsler_distance(
    height: torch.Tensor,
    cell_size: float = 1.0,
    *,
    source: tuple[int, int],
    target: tuple[int, int] | None = None,
    beta: float | torch.Tensor = 1.0,
    grade_gain: float = 0.0,
    w_energy: float = 1.0,
    w_drift: float = 1.0,
    connectivity: int = 16,
    samples: int = 4,
) -> LatticeDistance:
    r"""``d_F(source, .)`` on a height map, and the cheapest path to ``target``.

    ``d_F(x, y) = min`` over lattice paths from ``x`` to ``y`` of the summed edge costs,
    each edge cost being ``int F`` along the straight edge with
    ``F(d) = w_e ||d|| + w_d (beta + kappa [dz]_+ / l) [dz]_+`` (module docstring: formula,
    convexity, the tacking regime above :func:`critical_grade`, Rowe & Ross 1990). A
    quasi-metric: asymmetric on slopes (uphill costs more), triangle inequality exact.

    Args:
        height: ``[H, W]`` terrain heights (torch tensor or array), finite.
        cell_size: grid spacing, in the units of ``height``.
        source: ``(row, col)`` start cell.
        target: optional ``(row, col)`` goal cell; its cheapest path is returned.
        beta: drift scale per unit climb: a number or an ``[H, W]`` map (``>= 0``).
        grade_gain: ``kappa >= 0``, drift growth with the path's grade; ``0`` keeps ``F`` a
            convex Finsler norm (straight climbs), ``> 0`` makes steep climbs tack.
        w_energy, w_drift: non-negative weights of the length and drift terms.
        connectivity: 8 (neighbours) or 16 (neighbours and knight moves).
        samples: pieces per edge for the integral of ``F`` (exact on planes).

    Returns:
        :class:`LatticeDistance` ``(distance [H, W], path, predecessor [H, W])``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.geometry import finsler_distance
        >>> rows = torch.arange(6, dtype=torch.float64)
        >>> height = 0.5 * rows[:, None].expand(6, 5)  # a uniform slope rising with the row
        >>> up = finsler_distance(height, source=(0, 2), target=(5, 2))
        >>> down = finsler_distance(height, source=(5, 2), target=(0, 2))
        >>> up.distance[5, 2] > down.distance[0, 2]  # climbing pays
        tensor(True)
        >>> round((up.distance[5, 2] - down.distance[0, 2]).item(), 6)  # beta * total climb
        2.5
        >>> up.path[0], up.path[-1]
        ((0, 2), (5, 2))
    """
    height, _, _ = _check_inputs(height, cell_size, beta, samples)
    H, W = height.shape
    sr, sc = _check_cell("source", source, H, W)
    tgt = None if target is None else _check_cell("target", target, H, W)
    src, dst, cost = lattice_edge_costs(
        height,
        cell_size,
        beta=beta,
        grade_gain=grade_gain,
        w_energy=w_energy,
        w_drift=w_drift,
        connectivity=connectivity,
        samples=samples,
    )
    dist, pred = _dijkstra(H * W, src.numpy(), dst.numpy(), cost.numpy(), sr * W + sc)
    path = None
    if tgt is not None:
        node = tgt[0] * W + tgt[1]
        if not math.isfinite(dist[node]):
            raise ValueError(f"target={target!r} is unreachable from source={source!r}.")
        cells = []
        while node != -1:
            cells.append(divmod(node, W))
            node = pred[node]
        path = cells[::-1]
    return LatticeDistance(
        distance=torch.tensor(dist, dtype=torch.float64).view(H, W),
        path=path,
        predecessor=torch.tensor(pred, dtype=torch.long).view(H, W),
    )
