"""The grade-gain drift of the continuous Finsler cost (geometry.cost, issue 10):
``drift = (beta + kappa [g]_+) [up . v]_+`` with ``g`` the motion's grade.

Properties (hypothesis): positive 1-homogeneity, asymmetry, the lattice's edge cost as its
integral along a straight uniform-grade edge, not subadditive for ``kappa > 0``; and the
default ``grade_gain = 0`` leaves every existing number bit-identical."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from firl_torchrl import FinslerTransform, keys
from firl_torchrl.geometry import (
    FinslerCost,
    critical_grade,
    drift_cost,
    energy_cost,
    finsler_cost,
    friction_cost,
    lattice_edge_costs,
    motion_grade,
    terrain_finsler_cost,
)

EZ = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
X = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
coord = st.floats(-5.0, 5.0, allow_nan=False)
vec = st.tuples(coord, coord, coord).map(lambda t: torch.tensor(t, dtype=torch.float64))
weight = st.one_of(st.just(0.0), st.floats(1e-3, 5.0))
gain = st.one_of(st.just(0.0), st.floats(1e-3, 100.0))


def F(v, up=EZ, *, beta=1.0, grade_gain=0.0, w_e=1.0, w_d=1.0, w_f=0.0):
    return finsler_cost(
        v,
        v,
        up,
        EZ,
        X,
        None,
        w_energy=w_e,
        w_drift=w_d,
        w_friction=w_f,
        beta=beta,
        lam=1.0,
        grade_gain=grade_gain,
    )


@settings(max_examples=200, deadline=None)
@given(v=vec, t=st.one_of(st.just(0.0), st.floats(1e-3, 20.0)), beta=weight, kappa=gain)
def test_positively_one_homogeneous(v, t, beta, kappa):
    if float(torch.linalg.vector_norm(v[:2])) < 1e-6:
        v = v + torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64)  # no vertical climb (inf)
    a, b = F(t * v, beta=beta, grade_gain=kappa), t * F(v, beta=beta, grade_gain=kappa)
    assert math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-9)


@settings(max_examples=200, deadline=None)
@given(v=vec, beta=weight, kappa=gain)
def test_asymmetric_climbing_pays(v, beta, kappa):
    if float(torch.linalg.vector_norm(v[:2])) < 1e-6:
        v = v + torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64)
    up, down = (v, -v) if v[2] >= 0 else (-v, v)
    f_up, f_down = F(up, beta=beta, grade_gain=kappa), F(down, beta=beta, grade_gain=kappa)
    g = float(motion_grade(up))
    expected = (beta + kappa * g) * float(up[2])  # the descent pays no drift
    assert math.isclose(float(f_up - f_down), expected, rel_tol=1e-9, abs_tol=1e-9)
    if beta > 0 and float(up[2]) > 1e-3:
        assert f_up > f_down


@settings(max_examples=200, deadline=None)
@given(d=vec, T=st.floats(0.05, 10.0), beta=weight, kappa=gain, w_e=weight, w_d=weight)
def test_integral_along_a_straight_edge_is_the_lattice_edge_cost(d, T, beta, kappa, w_e, w_d):
    """``int_0^T F(d / T) dt = terrain_finsler_cost(d)`` (the lattice's local cost)."""
    if float(torch.linalg.vector_norm(d[:2])) < 1e-6:
        d = d + torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64)
    cont = F(d / T, beta=beta, grade_gain=kappa, w_e=w_e, w_d=w_d) * T
    lat = terrain_finsler_cost(d, beta=beta, grade_gain=kappa, w_energy=w_e, w_drift=w_d)
    assert math.isclose(float(cont), float(lat), rel_tol=1e-9, abs_tol=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    grade=st.floats(0.0, 1.2),
    angle=st.floats(0.0, 2 * math.pi),
    kappa=gain,
    beta=weight,
)
def test_transform_on_a_plane_gives_the_lattice_edge_costs(grade, angle, kappa, beta):
    """On a planar height map (uniform grade) every lattice edge's ``int F`` equals the
    FinslerTransform's cost (``up_key=None``: the climb rate) at the edge's velocity times
    its duration."""
    cs = 0.5
    gx, gy = grade * math.cos(angle), grade * math.sin(angle)
    ii, jj = torch.meshgrid(torch.arange(5.0), torch.arange(5.0), indexing="ij")
    height = (gx * jj * cs + gy * ii * cs).to(torch.float64)
    src, dst, cost = lattice_edge_costs(height, cs, beta=beta, grade_gain=kappa, samples=4)
    W = height.shape[1]
    dx = (dst % W - src % W).to(torch.float64) * cs
    dy = (dst // W - src // W).to(torch.float64) * cs
    dz = height.view(-1)[dst] - height.view(-1)[src]
    T = 0.8
    v = torch.stack((dx, dy, dz), -1) / T
    t = FinslerTransform(
        w_friction=0.0,
        beta=beta,
        grade_gain=kappa,
        up_key=None,
        normal_key=None,
        heading_key=None,
        mass_matrix_key=None,
        qvel_key="v",
        body_linvel_key="v",
    )
    f = t(TensorDict({"v": v.float()}, [len(v)]))[keys.FINSLER_COST][:, 0].double() * T
    torch.testing.assert_close(f, cost, rtol=1e-5, atol=1e-5)


def test_not_subadditive_for_a_grade_gain_tacking_is_cheaper():
    """Steeper than the critical grade, two traverses beat the direct climb (kappa > 0)."""
    kappa, s = 80.0, 0.4
    g = critical_grade(kappa)
    assert g < s
    # climb 1 m of height: direct at grade s, or two traverses at grade g
    direct = torch.tensor([0.0, 1.0 / s, 1.0], dtype=torch.float64)
    along = math.sqrt((1.0 / g) ** 2 - (1.0 / s) ** 2) / 2  # half the across-slope travel
    d1 = torch.tensor([along, 0.5 / s, 0.5], dtype=torch.float64)
    d2 = torch.tensor([-along, 0.5 / s, 0.5], dtype=torch.float64)
    assert torch.allclose(d1 + d2, direct)
    assert F(d1, grade_gain=kappa) + F(d2, grade_gain=kappa) < F(direct, grade_gain=kappa)
    # kappa = 0: a Randers norm, subadditive
    assert F(d1) + F(d2) >= F(direct) - 1e-12


@settings(max_examples=100, deadline=None)
@given(v=vec, up=vec, beta=weight, w_e=weight, w_d=weight, w_f=weight)
def test_grade_gain_zero_is_bit_identical(v, up, beta, w_e, w_d, w_f):
    """The default (0) computes exactly the terms it computed before the grade gain."""
    v32, up32 = v.float(), up.float()
    n = torch.tensor([0.0, 0.0, 1.0])
    h = torch.tensor([1.0, 0.0, 0.0])
    before = (
        w_e * energy_cost(v32)
        + drift_cost(v32, up32, w_d * beta)
        + friction_cost(v32, h, n, w_f * 1.0)
    )
    args = (v32, v32, up32, n, h, None)
    weights = dict(w_energy=w_e, w_drift=w_d, w_friction=w_f, beta=beta, lam=1.0)
    now = finsler_cost(*args, **weights)
    assert torch.equal(now, finsler_cost(*args, **weights, grade_gain=0.0))
    assert torch.equal(drift_cost(v32, up32, beta), drift_cost(v32, up32, beta, 0.0))
    if w_e and w_d * beta and w_f:  # every term on: the same sum in the same order
        assert torch.equal(now, before)


def test_default_module_state_and_numbers_unchanged():
    cost = FinslerCost()
    assert "grade_gain" not in cost.state_dict()  # old checkpoints load as before
    assert "grade_gain" in FinslerCost(grade_gain=2.0).state_dict()
    torch.manual_seed(0)
    td = TensorDict(
        {
            keys.QVEL: torch.randn(64, 2),
            keys.BODY_LINVEL: torch.randn(64, 3),
            keys.UP: torch.nn.functional.normalize(torch.randn(64, 3), dim=-1),
            keys.NORMAL: torch.nn.functional.normalize(torch.randn(64, 3), dim=-1),
            keys.HEADING: torch.randn(64, 3),
            keys.MASS_MATRIX: torch.eye(2).expand(64, 2, 2) * 2.0,
        },
        [64],
    )
    a = FinslerTransform()(td.clone())[keys.FINSLER_COST]
    b = FinslerTransform(grade_gain=0.0)(td.clone())[keys.FINSLER_COST]
    assert torch.equal(a, b)
    c = FinslerTransform(grade_gain=5.0)(td.clone())[keys.FINSLER_COST]
    assert (c >= a).all() and (c > a).any()


def test_motion_grade_and_vertical_climb():
    v = torch.tensor([[3.0, 4.0, 2.0], [3.0, 4.0, -2.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    g = motion_grade(v)
    assert g[0] == 0.4 and g[1] == 0 and math.isinf(g[2]) and g[3] == 0
    d = drift_cost(v, torch.tensor([0.0, 0.0, 1.0]), 1.0, 2.0)
    assert math.isinf(d[2]) and d[3] == 0 and d[1] == 0  # no nan at rest or downhill
