"""Traction control and anti-lock watch the slip the step ends on.

Checked two ways that do not share the model's code path: the end-of-step wheel speeds the limiter
predicts for a pedal (``wheels.coast_speeds`` plus ``wheels.pedal_response``) against the wheel step
itself (``wheels.spin_step`` then the differential's ``couple``) for the same torques; and the pedal it
returns against the fixed point ``p = slip_limit(target, slip(p))``, with the slip worked out here in
NumPy. Through the whole car, ``test_stepping.py`` holds every shipped scene's result at its dt to a
0.25 ms reference."""

import numpy as np
import pytest
import taichi as ti

from probe import group_field, store4, vec4
from ti_vehsim.engine.batch import ensure_init
from ti_vehsim.model import driver, wheels
from ti_vehsim.model.codes import Differential, SlipLimiter

A = ti.types.ndarray()
R = 0.23
REAR = np.array([[0.0, 0.0, 1.0, 1.0]])
INERTIA = np.array([[0.3, 0.3, 0.35, 0.35]])


@pytest.fixture(autouse=True)
def _f64():
    """Every kernel here runs in f64: initialised before each test, which may run on its own."""
    ensure_init("cpu", "f64")


@ti.kernel
def _wheel_step(wp: ti.template(), omega: A, u_w: A, u_new: A, kx: A, fx: A, t_drive: A, t_rest: A, t_brake: A,
                inertia: A, driven: A, carrier: ti.f64, dt: ti.f64, predicted: A, stepped: A):
    for i in range(omega.shape[0]):
        w, u0, u1, k, f = vec4(omega, i), vec4(u_w, i), vec4(u_new, i), vec4(kx, i), vec4(fx, i)
        td, tr, tb, inr, dv = vec4(t_drive, i), vec4(t_rest, i), vec4(t_brake, i), vec4(inertia, 0), vec4(driven, 0)
        g = wheels.gain(w, u0, k, inr, R, dt)
        n = dv.sum()
        store4(predicted, i, wheels.coast_speeds(w, u0, u1, f, tr, inr, R, g, dv, n, carrier, dt)
               + wheels.pedal_response(g * td, g, dv, n, carrier, dt)
               + wheels.pedal_response(-g * tb, g, dv, n, carrier, dt))
        free = wheels.spin_step(w, u0, u1, k, f, td, tr + tb, inr, R, dt)
        store4(stepped, i, wheels.couple(wp[None], free, w, g, dv, n, carrier, Differential.open, td.dot(dv), dt))


def _rows(*rows):
    return np.ascontiguousarray(np.array(rows, float))


@pytest.mark.parametrize("carrier", [0.0, 0.02 * 18.4 ** 2])  # clutch open; the FS car's engine in first gear
@pytest.mark.parametrize("dt", [0.00025, 0.004, 0.01])
def test_the_predicted_end_of_step_speeds_are_the_wheel_steps(carrier, dt):
    """Rolling wheels (no wheel stops in the step): the prediction is the step, to rounding."""
    wp = group_field(wheels.PARAMS, {"inertia": 0.3, "bearing_friction": 0.0, "lsd_preload": 0.0,
                                     "lsd_drive": 0.0, "lsd_coast": 0.0})
    omega = _rows([60.0, 61.0, 66.0, 64.0], [40.0, 40.5, 39.0, 43.0], [20.0, 21.0, 19.5, 22.0])
    u_w = _rows([13.9, 14.1, 14.0, 14.2], [9.6, 9.5, 9.3, 9.8], [4.7, 4.8, 4.9, 4.6])
    u_new = u_w + _rows([0.03] * 4, [-0.04] * 4, [0.02] * 4)
    kx = _rows([2.0e4, 2.1e4, 1.6e4, 1.5e4], [2.2e4, 2.2e4, 1.9e4, 1.8e4], [1.0e4, 1.1e4, 0.9e4, 1.2e4])
    fx = _rows([100.0, 120.0, 900.0, 700.0], [-800.0, -790.0, -500.0, -520.0], [0.0, 10.0, 300.0, 350.0])
    t_drive = _rows([0.0, 0.0, 240.0, 240.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 90.0, 90.0])
    t_rest = _rows([3.0] * 4, [2.5] * 4, [2.0] * 4)
    t_brake = _rows([0.0] * 4, [150.0, 150.0, 90.0, 90.0], [0.0] * 4)
    predicted, stepped = np.zeros_like(omega), np.zeros_like(omega)
    _wheel_step(wp, omega, u_w, u_new, kx, fx, t_drive, t_rest, t_brake, INERTIA, REAR, carrier, dt, predicted,
                stepped)
    assert np.all(stepped > 0.0)  # every wheel still rolling: the case the prediction is exact for
    np.testing.assert_allclose(predicted, stepped, rtol=1e-12, atol=1e-10)
    assert np.abs(stepped - omega).max() > 1e-3  # the step moved them: the check is not vacuous


@ti.kernel
def _limited(target: A, omega0: A, per_pedal: A, u_new: A, watched: A, model: ti.i32, max_slip: ti.f64,
             aggr: ti.f64, longitudinal: ti.i32, out: A):
    for i in range(target.shape[0]):
        out[i] = driver.limited_pedal(target[i], model, max_slip, aggr, longitudinal, vec4(watched, 0),
                                      vec4(omega0, i), vec4(per_pedal, i), R, vec4(u_new, i),
                                      ti.Vector([0.0, 0.0, 0.0, 0.0]))


def _slip_deg(p, omega0, per_pedal, u_new, watched):
    sl = (omega0 + per_pedal * p) * R - u_new
    sx = sl / np.maximum(np.abs(u_new + sl), np.abs(u_new))
    return np.degrees(np.arctan((np.abs(sx) * watched).max()))


def test_the_limited_pedal_is_the_fixed_point_of_the_limiter_on_the_end_slip():
    u = np.full((4, 4), 12.0)
    omega0 = u / R
    # full throttle would spin the rears to these slips; the fronts are not watched
    per = np.array([[0.0, 0.0, 1.0, 1.2], [0.0, 0.0, 4.0, 4.0], [0.0, 0.0, 12.0, 10.0], [0.0, 0.0, 0.1, 0.1]]) * 12.0 / R
    per[:, :2] = 30.0  # a front wheel that would slip a lot: ignored by traction control
    target = np.array([1.0, 0.8, 1.0, 1.0])
    half_width = 1.01 * target / 2 ** (driver.LIMITER_BISECTIONS + 1)  # the bisection's last interval
    for model, aggr in ((SlipLimiter.exponential, 120.0), (SlipLimiter.linear, 5.0)):
        out = np.zeros(4)
        _limited(target, np.ascontiguousarray(omega0), np.ascontiguousarray(per), u, REAR, int(model), 6.5, aggr, 1,
                 out)

        def excess(i, p):  # p - slip_limit(target, slip(p)): negative below the fixed point, positive above
            s = _slip_deg(p, omega0[i], per[i], u[i], REAR[0])
            if s <= 6.5:
                return p - target[i]
            lim = target[i] * (6.5 / s) ** (0.02 * aggr) if model == SlipLimiter.exponential else \
                target[i] - 0.01 * aggr * (s - 6.5)
            return p - np.clip(lim, 0.0, 1.0)

        for i in range(4):
            if _slip_deg(target[i], omega0[i], per[i], u[i], REAR[0]) <= 6.5:
                assert out[i] == target[i]  # below the limit at the target: untouched
                continue
            assert 0.0 < out[i] < target[i]
            assert excess(i, out[i] - half_width[i]) <= 0.0 <= excess(i, out[i] + half_width[i]), (model, i)
        assert out[3] == target[3]  # the last row never reaches the limit
        assert out[2] < out[1] * target[0] / target[1]  # a wheel that spins up faster gets less throttle
    _limited(target, np.ascontiguousarray(omega0), np.ascontiguousarray(per), u, REAR, int(SlipLimiter.off), 6.5,
             120.0, 1, out)
    np.testing.assert_array_equal(out, target)

