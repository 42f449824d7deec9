"""A synthetic run (no simulator needed): a car lapping an oval track, for demos and smoke tests."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .data import WHEELS, ReplayRun
from .meshes import DEFAULT_GEOMETRY


def demo_run(name: str = "demo", duration: float = 20.0, dt: float = 0.02, pace: float = 1.0,
             has_downforce: bool = True) -> ReplayRun:
    """An oval (two 25 m straights, two 12 m radius bends) driven at ``pace`` x a base speed."""
    geom = dict(DEFAULT_GEOMETRY, has_downforce=has_downforce)
    L, R = 25.0, 12.0
    per = 2 * L + 2 * np.pi * R

    def centre(s):
        s = np.mod(s, per)
        x = np.empty_like(s); y = np.empty_like(s); h = np.empty_like(s); k = np.zeros_like(s)
        a = s < L
        x[a], y[a], h[a] = s[a] - L / 2, -R, 0.0
        b = (s >= L) & (s < L + np.pi * R)
        th = (s[b] - L) / R
        x[b], y[b], h[b], k[b] = L / 2 + R * np.sin(th), -R * np.cos(th), th, 1 / R
        c = (s >= L + np.pi * R) & (s < 2 * L + np.pi * R)
        x[c], y[c], h[c] = L / 2 - (s[c] - L - np.pi * R), R, np.pi
        d = s >= 2 * L + np.pi * R
        th = (s[d] - 2 * L - np.pi * R) / R
        x[d], y[d], h[d], k[d] = -L / 2 - R * np.sin(th), R * np.cos(th), np.pi + th, 1 / R
        return x, y, h, k

    t = np.arange(0.0, duration, dt)
    # speed varies: faster on straights
    s = np.zeros_like(t); v = np.zeros_like(t)
    for i in range(1, len(t)):
        _, _, _, kk = centre(np.array([s[i - 1]]))
        target = (9.0 if kk[0] > 0 else 15.0) * pace
        v[i] = v[i - 1] + np.clip(target - v[i - 1], -8 * dt, 5 * dt)
        s[i] = s[i - 1] + v[i] * dt
    x, y, yaw, kap = centre(s)
    ay = v ** 2 * kap
    ax = np.gradient(v, dt)
    df = pd.DataFrame({
        "t": t, "x": x, "y": y, "yaw": np.unwrap(yaw), "z": -0.002 * v ** 2 * 0.1,
        "roll": -0.012 * ay / 9.81 * 2, "pitch": 0.01 * ax / 9.81 * 2, "vx": v, "vy": 0 * v,
        "speed": v, "yaw_rate": v * kap, "ax": ax, "ay": ay, "steer": np.arctan(geom["wheelbase"] * kap),
        "throttle": np.clip(ax / 5, 0, 1), "brake": np.clip(-ax / 8, 0, 1),
        "gear": np.clip(1 + (v // 5), 1, 5), "rpm": 3000 + 600 * (v % 5), "distance": s,
    })
    m = 280.0 * 9.81 / 4
    for w in WHEELS:
        left = 1 if w[1] == "l" else -1
        front = 1 if w[0] == "f" else -1
        df[f"fz_{w}"] = m * (1 + left * ay / 9.81 * 0.9 - front * ax / 9.81 * 0.4)
        df[f"omega_{w}"] = v / geom["wheel_radius"]
        df[f"spin_{w}"] = s / geom["wheel_radius"]
        df[f"zu_{w}"] = 0.01 * left * ay / 9.81 * 0.3
        df[f"zr_{w}"] = 0.0
        df[f"slip_angle_{w}"] = 0.02 * ay / 9.81
        df[f"slip_ratio_{w}"] = 0.02 * ax / 9.81
    sc = np.linspace(0, per, 200, endpoint=False)
    cx, cy, _, _ = centre(sc)
    track = {"centreline": np.c_[cx, cy], "width": np.full(len(sc), 4.0), "closed": True}
    return ReplayRun(name=name, trace=df, geometry=geom, track=track,
                     metrics={"lap_time": float(per / max(v.mean(), 1e-6)), "max_lat_g": float(ay.max() / 9.81)})
