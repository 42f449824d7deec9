"""Constants and small helpers shared by the device physics (``ti.func`` only, no kernels)."""

import taichi as ti

G = 9.80665
V_LOW = 1.0  # speed floor of the slip definitions [m/s]: smooth, finite slips down to standstill
RPM = 60.0 / (2.0 * 3.141592653589793)  # rad/s -> rpm
PI = 3.141592653589793
DEG = PI / 180.0

# Wheel order FL, FR, RL, RR. Static per-corner facts used in ti.static loops.
IS_LEFT = (1.0, 0.0, 1.0, 0.0)


@ti.func
def clamp(x, lo, hi):
    return ti.min(ti.max(x, lo), hi)


@ti.func
def wrap_angle(a):
    """Wrap to (-pi, pi]."""
    return a - 2.0 * PI * ti.floor((a + PI) / (2.0 * PI))


@ti.func
def atan(x):
    return ti.atan2(x, 1.0)

# Per-vehicle status codes (ti_vehsim.engine.batch.STATUS names them)
RUNNING = 0
OK = 1
DIVERGED = 2
RUNAWAY = 3
LIFT_OFF = 4
SPUN = 5
OFF_TRACK = 6
TIMEOUT = 7
