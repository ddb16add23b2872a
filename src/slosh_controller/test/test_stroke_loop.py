"""stroke_loop: with the bridge's double integrator the loop is the second-order system
x'' + 2 zeta w x' + w^2 x = 0; compare with its closed-form solutions."""
import math

import numpy as np
import pytest

from slosh_model.plant_case import load_case
from slosh_controller.stroke_loop import StrokeLoop, StrokeLoopError

DT = 0.005


def simulate(loop, x0, v0, t_end):
    """Sampled loop: a = law(x_k, v_k), held over dt, integrated exactly (as the bridge does)."""
    x, v = x0, v0
    xs = []
    for _ in range(int(round(t_end / DT)) + 1):
        xs.append(x)
        a = loop.command(x, v)
        x, v = x + v * DT + 0.5 * a * DT ** 2, v + a * DT
    return np.arange(len(xs)) * DT, np.array(xs)


def test_critically_damped_closed_form():
    case = load_case('600L')
    loop = StrokeLoop.for_case(case, ratio=10.0, zeta=1.0)
    w = case.omega0 / 10
    assert loop.omega == pytest.approx(w)
    x0, v0 = 0.02, -0.05
    t, x = simulate(loop, x0, v0, 15.0)
    ref = (x0 + (v0 + w * x0) * t) * np.exp(-w * t)
    assert np.max(np.abs(x - ref)) < 0.005 * max(abs(x0), abs(v0) / w)


def test_underdamped_closed_form():
    w, zeta = 0.5, 0.6
    loop = StrokeLoop(w, zeta)
    x0, v0 = 0.03, 0.0
    t, x = simulate(loop, x0, v0, 20.0)
    wd = w * math.sqrt(1 - zeta ** 2)
    ref = np.exp(-zeta * w * t) * (x0 * np.cos(wd * t) + (v0 + zeta * w * x0) / wd * np.sin(wd * t))
    assert np.max(np.abs(x - ref)) < 0.005 * x0


def test_terminal_velocity_removed_and_limit():
    loop = StrokeLoop(0.45, 1.0, output_limit=0.05)
    assert loop.command(0.0, 1.0) == -0.05 and loop.saturated
    assert loop.command(0.01, 0.0) == pytest.approx(-0.45 ** 2 * 0.01)
    assert loop.command(float('nan'), 0.0) == 0.0
    # a hexapod coasting at 0.05 m/s is brought back: x -> 0, v -> 0
    t, x = simulate(StrokeLoop(0.45, 1.0), 0.0, 0.05, 30.0)
    assert abs(x[-1]) < 1e-3
    # peak excursion of the critically damped coast: v0 / (w e)
    assert np.max(x) == pytest.approx(0.05 / (0.45 * math.e), rel=0.01)


def test_invalid():
    with pytest.raises(StrokeLoopError):
        StrokeLoop(0.0)
    with pytest.raises(StrokeLoopError):
        StrokeLoop(1.0, zeta=-1)
