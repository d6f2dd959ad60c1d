"""The physical slip hazard (firl_torchrl.geometry.hazard): zero on flat ground at rest,
monotone in the gradient along the motion and in the lateral slip speed, in [0, 1], clear
errors on bad input, and the lattice study's formula."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from firl_torchrl.geometry import (
    friction_utilisation,
    gravity_traction,
    slip_hazard,
    slip_probability,
    slip_rate,
)

SETTINGS = settings(max_examples=60, deadline=None)
GRADE = st.floats(-3.0, 3.0, allow_nan=False)
SPEED = st.floats(-5.0, 5.0, allow_nan=False)
ANGLE = st.floats(0.0, 2 * math.pi)


def _p(grade_x, grade_y, angle, lateral_speed=0.0, exposure=1.0):
    grad = torch.tensor([grade_x, grade_y], dtype=torch.float64)
    heading = torch.tensor([math.cos(angle), math.sin(angle)], dtype=torch.float64)
    return slip_hazard(
        grad,
        heading,
        exposure,
        lateral_speed=torch.tensor(lateral_speed, dtype=torch.float64),
        dim=None,
    )


def test_zero_on_flat_ground_at_rest():
    # exactly zero, not a sigmoid's 1e-11
    for angle in (0.0, 1.0, 2.5):
        assert _p(0.0, 0.0, angle).item() == 0.0
    assert slip_rate(torch.zeros(3)).eq(0).all()
    assert (
        friction_utilisation(torch.zeros(2), torch.zeros(2), lateral_speed=torch.zeros(2))
        .eq(0)
        .all()
    )
    # at rest there is no exposure: zero even on a steep slope
    assert _p(0.0, 2.0, math.pi / 2, exposure=0.0).item() == 0.0


def test_grows_with_the_gradient_along_the_motion():
    grades = torch.linspace(0.0, 1.5, 31, dtype=torch.float64)
    up = torch.tensor([0.0, 1.0], dtype=torch.float64)
    grad = torch.stack((torch.zeros_like(grades), grades), -1)
    p = slip_hazard(grad, up.expand_as(grad), 1.0, dim=None)
    assert (p.diff() > 0).all()
    assert p[0] == 0 and p[-1] > 0.019  # saturates at 1 - exp(-lam_max)
    # downhill needs traction alike
    assert torch.allclose(p, slip_hazard(-grad, up.expand_as(grad), 1.0, dim=None))


def test_grows_with_lateral_speed():
    v = torch.linspace(0.0, 3.0, 31, dtype=torch.float64)
    z = torch.zeros_like(v)
    u = friction_utilisation(z, z, lateral_speed=v, slip_speed=1.0)
    assert torch.allclose(u, v)
    p = slip_probability(slip_rate(u), 1.0, dim=None)
    assert p[0] == 0 and (p.diff() >= 0).all()
    assert (p[:16].diff() > 0).all()  # strictly, until the rate saturates (u = 1.5)


@SETTINGS
@given(gx=GRADE, gy=GRADE, angle=ANGLE, v=SPEED, exposure=st.floats(0.0, 100.0))
def test_probability_in_unit_interval(gx, gy, angle, v, exposure):
    p = _p(gx, gy, angle, v, exposure).item()
    assert 0.0 <= p <= 1.0


@SETTINGS
@given(
    g=st.floats(0.0, 3.0),
    dg=st.floats(1e-3, 1.0),
    lat=st.floats(-2.0, 2.0),
    v=SPEED,
    dv=st.floats(1e-3, 2.0),
)
def test_monotone_in_each_demand(g, dg, lat, v, dv):
    """u and the rate never decrease when a demand grows in magnitude."""
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    u0 = friction_utilisation(t(g), t(lat), lateral_speed=t(v))
    u1 = friction_utilisation(t(g + dg), t(lat), lateral_speed=t(v))
    u2 = friction_utilisation(t(g), t(lat), lateral_speed=t(abs(v) + dv))
    assert u1 > u0 and u2 > u0
    assert slip_rate(u1) >= slip_rate(u0) and slip_rate(u2) >= slip_rate(u0)


def test_matches_the_lattice_study_formula():
    """The study's rate lam_max sigmoid((u - 1)/w), to the sigmoid(-1/w) shift."""
    u = torch.linspace(0.0, 3.0, 101, dtype=torch.float64)
    study = 0.02 * torch.sigmoid((u - 1.0) / 0.04)
    assert torch.allclose(slip_rate(u, 0.02, 0.04), study, atol=1e-12, rtol=0)
    # study: u = sqrt((g_along/mu_a)^2 + (g_lat/mu_l)^2), g_lat = -gx ey + gy ex
    grad = torch.tensor([0.3, 0.5], dtype=torch.float64)
    e = torch.tensor([0.6, 0.8], dtype=torch.float64)
    along, lat = gravity_traction(grad, e)
    assert along.item() == pytest.approx(0.3 * 0.6 + 0.5 * 0.8)
    assert lat.item() == pytest.approx(-0.3 * 0.8 + 0.5 * 0.6)
    u = friction_utilisation(along, lat, 0.62, 0.5)
    assert u.item() == pytest.approx(math.hypot(along.item() / 0.62, lat.item() / 0.5))
    # the integral along an edge: 1 - exp(-sum lam ds)
    rates = torch.tensor([0.01, 0.02, 0.03], dtype=torch.float64)
    assert slip_probability(rates, 0.1).item() == pytest.approx(1 - math.exp(-0.006))


def test_batched_and_differentiable():
    grad = torch.randn(6, 4, 8, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    heading = torch.tensor([0.0, 1.0], dtype=torch.float64).expand_as(grad)
    p = slip_hazard(grad, heading, 0.25 / 8)
    assert p.shape == (6, 4)
    g = torch.zeros(3, 2, dtype=torch.float64, requires_grad=True)  # flat: u = 0
    v = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    slip_hazard(
        g,
        torch.tensor([[1.0, 0.0]] * 3, dtype=torch.float64),
        1.0,
        lateral_speed=v,
        width=0.5,
        dim=None,
    ).sum().backward()
    assert torch.isfinite(g.grad).all() and torch.isfinite(v.grad).all()
    g2 = torch.tensor([0.0, 0.6], dtype=torch.float64, requires_grad=True)
    slip_hazard(g2, torch.tensor([0.0, 1.0], dtype=torch.float64), 1.0, dim=None).backward()
    assert g2.grad[1] > 0


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: friction_utilisation(torch.ones(1), torch.ones(1), mu_along=-0.5), "mu_along"),
        (lambda: friction_utilisation(torch.ones(1), torch.ones(1), mu_lateral=0.0), "mu_lateral"),
        (
            lambda: friction_utilisation(
                torch.ones(1), torch.ones(1), lateral_speed=torch.ones(1), slip_speed=-1.0
            ),
            "slip_speed",
        ),
        (lambda: slip_rate(torch.ones(1), width=-0.04), "width"),
        (lambda: slip_rate(torch.ones(1), lam_max=-0.02), "lam_max"),
        (lambda: slip_rate(-torch.ones(1)), "u"),
        (lambda: slip_probability(-torch.ones(2), 0.1), "rate"),
        (lambda: slip_probability(torch.ones(2), -0.1), "exposure"),
        (lambda: slip_probability(torch.ones(2), torch.tensor([0.1, -0.01])), "exposure"),
        (lambda: gravity_traction(torch.ones(2), torch.zeros(2)), "heading"),
        (lambda: gravity_traction(torch.ones(3), torch.ones(3)), "grad"),
    ],
)
def test_bad_input_names_the_parameter(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_error_message_names_value_and_fix():
    with pytest.raises(ValueError, match=r"mu_along=-0.5.*0\.62"):
        friction_utilisation(torch.ones(1), torch.ones(1), mu_along=-0.5)
    with pytest.raises(ValueError, match=r"exposure=-0.1.*\|v\| dt"):
        slip_probability(torch.ones(1), -0.1)
