"""Road profiles: flat, step, sine and random ISO 8608 roughness, in space or time (post rig)."""

import taichi as ti

from .common import IS_LEFT, PI, sincos

N_BANDS = 32  # ISO 8608 harmonics, log-spaced over 0.011..2.83 cycles/m


@ti.func
def hash_unit(seed, side, k):
    """Counter-based hash -> [0, 1): independent of threads and batch layout (taichi.md pitfall 8)."""
    h = ti.cast(seed, ti.u32) * ti.u32(747796405) + ti.cast(side * 131 + k, ti.u32) * ti.u32(2891336453)
    h ^= h >> ti.u32(16)
    h *= ti.u32(2246822519)
    h ^= h >> ti.u32(13)
    h *= ti.u32(3266489917)
    h ^= h >> ti.u32(16)
    return ti.cast(h >> ti.u32(8), ti.f32) / 16777216.0


@ti.func
def profile_height(x, seed, height, road: ti.template(), side, profile, time_input):
    """Height of one wheel track at coordinate x (metres along the path, or seconds on a rig)."""
    z = 0.0
    if profile == 1:  # step, rounded over road.ramp (a tyre envelops a kerb; an ideal step would give
        # the tyre damper an infinite velocity)
        u = ti.min(ti.max((x - road.at[None]) / road.ramp[None], 0.0), 1.0)
        z = height * u * u * (3.0 - 2.0 * u)
    elif profile == 2:  # sine
        if x >= road.at[None]:
            w = 1.0 / road.wavelength[None]
            if time_input != 0:
                w = road.frequency[None]
            sn, _ = sincos(2.0 * PI * w * (x - road.at[None]))
            z = height * sn
    elif profile == 3:  # ISO 8608
        if x > 0.0:
            for k in range(N_BANDS):
                phase = 2.0 * PI * hash_unit(seed, side, k)
                _, cs = sincos(2.0 * PI * road.band_n[k] * x + phase)
                z += road.band_amp[k] * cs
            ramp = ti.min(x / 2.0, 1.0)  # blend in over the first 2 m from the static (flat) start
            z *= ramp * ramp * (3.0 - 2.0 * ramp)
    return z


@ti.func
def road_heights(s, t, cx, seed, height, road: ti.template(), profile, time_input):
    """Road height under each wheel (vec4). Space input: the wheel's station s + x_i along the path."""
    zr = ti.Vector([0.0, 0.0, 0.0, 0.0])
    if profile != 0:
        for w in ti.static(range(4)):
            side = 0 if ti.static(IS_LEFT[w] > 0.5) else 1
            x = s + cx[w]
            if time_input != 0:
                x = t
            z = profile_height(x, seed, height, road, side, profile, time_input)
            zr[w] = z * road.side_mask[None][w]
    return zr
