"""Properties of the Finsler cost terms (firl_torchrl.geometry.cost)."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from firl_torchrl.geometry import (
    FinslerCost,
    SlopeBeta,
    drift_cost,
    energy_cost,
    finsler_cost,
    friction_cost,
)

SETTINGS = settings(max_examples=60, deadline=None)


def _state(seed: int, batch: tuple[int, ...] = (5,), nv: int = 4):
    """A random state: SPD mass matrix, unit normal, uphill direction and heading."""
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(*batch, nv, nv, generator=g, dtype=torch.float64)
    mass = a @ a.transpose(-1, -2) + 0.1 * torch.eye(nv, dtype=torch.float64)
    normal = torch.nn.functional.normalize(
        torch.randn(*batch, 3, generator=g, dtype=torch.float64) * 0.2
        + torch.tensor([0, 0, 1.0], dtype=torch.float64),
        dim=-1,
    )
    z = torch.tensor([0, 0, 1.0], dtype=torch.float64)
    up = z - (normal * z).sum(-1, keepdim=True) * normal
    up = torch.nn.functional.normalize(up, dim=-1)
    heading = torch.randn(*batch, 3, generator=g, dtype=torch.float64)
    return dict(mass_matrix=mass, up=up, normal=normal, heading=heading)


def _vel(seed: int, batch: tuple[int, ...] = (5,), nv: int = 4, scale: float = 1.0):
    g = torch.Generator().manual_seed(seed)
    return (
        scale * torch.randn(*batch, nv, generator=g, dtype=torch.float64),
        scale * torch.randn(*batch, 3, generator=g, dtype=torch.float64),
    )


WEIGHTS = st.fixed_dictionaries(
    {
        "w_energy": st.floats(0, 5),
        "w_drift": st.floats(0, 5),
        "w_friction": st.floats(0, 5),
        "beta": st.floats(0, 5),
        "lam": st.floats(0, 5),
    }
)


def _F(q, v, s, **w):
    return finsler_cost(q, v, s["up"], s["normal"], s["heading"], s["mass_matrix"], **w)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), t=st.floats(0, 100), w=WEIGHTS)
def test_positive_homogeneity(seed, t, w):
    s = _state(seed)
    q, v = _vel(seed + 1)
    torch.testing.assert_close(_F(t * q, t * v, s, **w), t * _F(q, v, s, **w), rtol=1e-9, atol=1e-9)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), w=WEIGHTS)
def test_subadditivity_and_nonnegativity(seed, w):
    s = _state(seed)
    q1, v1 = _vel(seed + 1)
    q2, v2 = _vel(seed + 2, scale=3.0)
    f12 = _F(q1 + q2, v1 + v2, s, **w)
    assert (f12 <= _F(q1, v1, s, **w) + _F(q2, v2, s, **w) + 1e-9).all()
    assert (f12 >= 0).all()


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), w_drift=st.floats(0.1, 5), beta=st.floats(0.1, 5))
def test_asymmetry_when_drift_is_on(seed, w_drift, beta):
    s = _state(seed)
    q, v = _vel(seed + 1)
    along = (v * s["up"]).sum(-1)
    fwd = _F(q, v, s, w_drift=w_drift, beta=beta)
    bwd = _F(-q, -v, s, w_drift=w_drift, beta=beta)
    # the energy and friction terms are symmetric; the difference is exactly the drift flip
    torch.testing.assert_close(fwd - bwd, w_drift * beta * along, rtol=1e-9, atol=1e-9)
    moving_along = along.abs() > 1e-6
    assert (fwd[moving_along] != bwd[moving_along]).all()


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), w_energy=st.floats(0.01, 5))
def test_zero_iff_zero_velocity(seed, w_energy):
    s = _state(seed)
    q, v = _vel(seed + 1)
    nonzero = _F(q, v, s, w_energy=w_energy)
    assert (nonzero > 0).all()
    zero = _F(torch.zeros_like(q), torch.zeros_like(v), s, w_energy=w_energy)
    assert (zero == 0).all()


def test_energy_is_sqrt_twice_kinetic_energy():
    m = torch.tensor([[2.0, 0.5], [0.5, 1.0]])
    q = torch.tensor([1.0, -2.0])
    kinetic = 0.5 * q @ m @ q
    torch.testing.assert_close(energy_cost(q, m), torch.sqrt(2 * kinetic))
    torch.testing.assert_close(energy_cost(q), q.norm())


def test_terms_by_hand():
    n = torch.tensor([0.0, 0.0, 1.0])
    h = torch.tensor([1.0, 0.0, 0.0])
    up = torch.tensor([1.0, 0.0, 0.0])
    v = torch.tensor([2.0, -3.0, 7.0])  # the normal component (7) is no slip
    assert friction_cost(v, h, n, lam=0.5).item() == pytest.approx(1.5)
    assert drift_cost(v, up, beta=2.0).item() == pytest.approx(4.0)
    assert drift_cost(-v, up, beta=2.0).item() == 0.0
    # heading is projected into the tangent plane before use
    tilted = torch.tensor([1.0, 0.0, 5.0])
    assert friction_cost(v, tilted, n).item() == pytest.approx(3.0)


@pytest.mark.parametrize("batch", [(), (4,), (6, 4)])
def test_batched_shapes_and_gradients(batch):
    s = _state(0, batch=batch)
    q, v = _vel(1, batch=batch)
    q.requires_grad_(True)
    v.requires_grad_(True)
    f = _F(q, v, s, w_drift=2.0)
    assert f.shape == batch
    f.sum().backward()
    assert torch.isfinite(q.grad).all() and torch.isfinite(v.grad).all()


def test_gradient_finite_at_rest():
    q = torch.zeros(3, requires_grad=True)
    v = torch.zeros(3, requires_grad=True)
    n = torch.tensor([0.0, 0.0, 1.0])
    f = finsler_cost(q, v, n, n, torch.tensor([1.0, 0, 0]))
    f.backward()
    assert torch.isfinite(q.grad).all() and torch.isfinite(v.grad).all()


@pytest.mark.parametrize("name", ["w_energy", "w_drift", "w_friction", "beta", "lam"])
def test_negative_weight_raises(name):
    with pytest.raises(ValueError, match=name):
        FinslerCost(**{name: -1.0})
    q, v = torch.ones(3), torch.ones(3)
    with pytest.raises(ValueError, match=name):
        finsler_cost(q, v, v, v, v, **{name: -0.5})


def test_bad_mass_matrix_raises():
    q = torch.ones(3)
    v = torch.ones(3)
    e = torch.tensor([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"mass_matrix must have shape \[\.\.\., 3, 3\]"):
        finsler_cost(q, v, e, e, e, torch.eye(4))
    with pytest.raises(ValueError, match="not positive definite"):
        finsler_cost(q, v, e, e, e, -torch.eye(3))
    with pytest.raises(ValueError, match="not symmetric"):
        finsler_cost(q, v, e, e, e, torch.tensor([[1.0, 1, 0], [0, 1, 0], [0, 0, 1]]))


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_velocity_raises(bad):
    """Decision: a non-finite velocity is an error (a diverged sim), never a silent 0."""
    e = torch.tensor([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="qvel holds 1 non-finite"):
        finsler_cost(torch.tensor([1.0, bad, 0.0]), e, e, e, e)
    with pytest.raises(ValueError, match="body_linvel"):
        FinslerCost()(e, torch.tensor([bad, 0.0, 0.0]), e, e, e)


def test_beta_constant_callable_and_key_agree():
    s = _state(3, batch=(7,))
    q, v = _vel(4, batch=(7,))
    state = TensorDict({("physics", "normal"): s["normal"], "b": torch.full((7, 1), 0.7)}, [7])
    args = (q, v, s["up"], s["normal"], s["heading"], s["mass_matrix"])
    const = FinslerCost(beta=0.7)(*args)
    from_key = FinslerCost(beta="b")(*args, state=state)
    from_fn = FinslerCost(beta=lambda td: td["b"].squeeze(-1))(*args, state=state)
    torch.testing.assert_close(const, from_key.to(const.dtype))
    torch.testing.assert_close(const, from_fn.to(const.dtype))
    with pytest.raises(ValueError, match="state"):
        FinslerCost(beta="b")(*args)
    with pytest.raises(KeyError, match="'missing'"):
        FinslerCost(beta="missing")(*args, state=state)


def test_slope_beta_grows_with_slope():
    beta = SlopeBeta(base=1.0, gain=2.0)
    angles = torch.tensor([0.0, 0.1, 0.2])
    normals = torch.stack([torch.sin(angles), torch.zeros(3), torch.cos(angles)], -1)
    out = beta(TensorDict({("physics", "normal"): normals}, [3]))
    torch.testing.assert_close(out, 1.0 + 2.0 * angles)
    with pytest.raises(ValueError, match="gain"):
        SlopeBeta(gain=-1.0)


def test_state_dict_round_trip():
    a = FinslerCost(w_energy=0.3, w_drift=2.0, w_friction=0.1, beta=1.5, lam=0.25)
    b = FinslerCost()
    b.load_state_dict(a.state_dict())
    for name in ("w_energy", "w_drift", "w_friction", "beta", "lam"):
        assert getattr(b, name).item() == pytest.approx(getattr(a, name).item())
    assert math.isclose(float(b.lam), 0.25)
