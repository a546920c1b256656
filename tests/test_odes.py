"""lib.study.odes: the worked Euler / RK4 example of notebook 04, on torchdiffeq."""
from __future__ import annotations

import math

import pytest
import torch

from lib import config
from lib.study import odes
from lib.errors import ConfigError
from lib.models.pilotnet import ODEFunc


def test_one_euler_step_is_h_plus_dt_f():
    torch.manual_seed(0)
    f = ODEFunc().double()
    h0 = torch.randn(5, 50, dtype=torch.float64)
    with torch.no_grad():
        want = h0 + config.DT * f(None, h0)
    torch.testing.assert_close(odes.solve(f, h0, config.DT, "euler", 1), want, rtol=0, atol=1e-12)


def test_rk4_matches_the_exact_linear_solution():
    ode = odes.damped_rotation(freq_hz=4.0, damping=2.0)
    h0 = torch.tensor([[1.0, 0.0], [0.3, -0.7]], dtype=torch.float64)
    exact = ode.exact(h0, config.DT)
    # rotation by w*t and decay exp(-d t), by hand
    w, t = 2 * math.pi * 4.0, config.DT
    c, s, decay = math.cos(w * t), math.sin(w * t), math.exp(-2.0 * t)
    by_hand = decay * torch.tensor([[c, s], [0.3 * c + 0.7 * s, 0.3 * s - 0.7 * c]], dtype=torch.float64)
    torch.testing.assert_close(exact, by_hand, rtol=1e-12, atol=1e-12)
    err = lambda m, n: float((odes.solve(ode, h0, t, m, n) - exact).abs().max())  # noqa: E731
    assert err("rk4", 64) < 1e-8
    # the orders: halving the step divides the error by ~2 (Euler) and ~16 (RK4)
    assert 1.6 < err("euler", 8) / err("euler", 16) < 2.4
    assert 12 < err("rk4", 4) / err("rk4", 8) < 20


def test_solver_errors_rows_and_gap():
    ode = odes.damped_rotation()
    h0 = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    rows = odes.solver_errors(ode, h0, steps=(1, 2, 4), exact=ode.exact(h0, config.DT))
    assert [(r["method"], r["steps"]) for r in rows] == [("euler", 1), ("euler", 2), ("euler", 4),
                                                         ("rk4", 1), ("rk4", 2), ("rk4", 4)]
    assert [r["f_evals"] for r in rows] == [1, 2, 4, 4, 8, 16]
    by = {(r["method"], r["steps"]): r["relative_error"] for r in rows}
    assert by[("rk4", 1)] < by[("euler", 1)] and by[("euler", 4)] < by[("euler", 1)]
    gap = odes.euler_rk4_gap(ode, h0)
    assert gap["rk4_error"] < gap["euler_error"] and gap["move"] > 0
    t, h = odes.trajectory(ode, h0, 0.4, config.DT, "rk4")
    assert t.shape == (11,) and h.shape == (11, 1, 2) and t[-1] == pytest.approx(0.4)


def test_solve_refuses_bad_arguments():
    ode = odes.damped_rotation()
    h0 = torch.zeros(1, 2, dtype=torch.float64)
    with pytest.raises(ConfigError, match="dopri5"):
        odes.solve(ode, h0, method="dopri5")
    with pytest.raises(ConfigError, match="steps=0"):
        odes.solve(ode, h0, steps=0)
