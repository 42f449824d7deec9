"""Engine torque table, rev limiter, slipper clutch, gearbox with the thesis's two shift rules,
final drive, efficiency and an open differential."""

import taichi as ti

from .common import RPM

MAX_TABLE = 32
MAX_GEARS = 8
assert MAX_TABLE & (MAX_TABLE - 1) == 0, "table_torque's binary search needs a power of two"
SEARCH_HALVES = tuple(MAX_TABLE >> j for j in range(1, MAX_TABLE.bit_length()))  # 16, 8, 4, 2, 1


@ti.func
def table_torque(p: ti.template(), rpm):
    """Full-throttle torque by linear interpolation in the table (flat beyond its ends).

    The interval tq_rpm[k-1] <= rpm < tq_rpm[k] is found by a branch-free binary search: k counts the
    table entries at or below rpm. The table increases strictly and is padded with its last entry, which
    lies above rpm here, so the count over all MAX_TABLE entries is the count over the first n_tq (a
    linear scan of the 31 intervals was 7 % of a step)."""
    tq = p.tq_val[0]
    n = p.n_tq
    if rpm >= p.tq_rpm[n - 1]:
        tq = p.tq_val[n - 1]
    elif rpm > p.tq_rpm[0]:
        k = 0
        for half in ti.static(SEARCH_HALVES):
            k = ti.select(p.tq_rpm[k + half - 1] <= rpm, k + half, k)
        r0 = p.tq_rpm[k - 1]
        r1 = p.tq_rpm[k]
        tq = p.tq_val[k - 1] + (p.tq_val[k] - p.tq_val[k - 1]) * (rpm - r0) / (r1 - r0)
    return tq


@ti.func
def gear_ratio(p: ti.template(), gear):
    """Overall ratio (gearbox x final drive) of a 1-based gear."""
    g = 0.0
    for k in ti.static(range(MAX_GEARS)):
        if gear == k + 1:
            g = p.ratios[k]
    return g


@ti.func
def wheel_rpm(p: ti.template(), omega):
    """Engine speed the driven wheels ask for through an open differential: mean driven-wheel speed."""
    return (omega.dot(p.driven) / p.n_driven) * RPM


@ti.func
def engine_torque(p: ti.template(), rpm_wheels, throttle, shifting):
    """Engine torque [N m] and the engine speed it runs at [rpm]: never below the slipper-clutch speed,
    no torque at or above the rev limit, none while a shift is in progress."""
    rpm = ti.max(rpm_wheels, p.clutch_rpm)
    tq = table_torque(p, rpm) * throttle
    if rpm >= p.rev_limit or shifting:
        tq = 0.0
    return tq, rpm


@ti.func
def next_gear(p: ti.template(), gear, rpm_wheels):
    """The thesis's rules: up a gear above the upshift speed; down a gear when the engine would then
    still be below the target downshift speed."""
    g = gear
    ratio = gear_ratio(p, gear)
    if rpm_wheels > p.upshift_rpm and gear < p.n_gears:
        g = gear + 1
    elif gear > 1:
        if rpm_wheels * gear_ratio(p, gear - 1) / ratio < p.downshift_rpm:
            g = gear - 1
    return g
