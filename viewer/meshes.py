"""Procedural trimesh models for the replay viewer: chassis, wheel (tyre + rim), cone.

All meshes are built in SI units from the vehicle geometry dict (docs/CONTRACTS.md):
``wheelbase, track_front, track_rear, cg_to_front_axle, cg_height, wheel_radius,
has_downforce``.  Axes follow ISO 8855 (x forward, y left, z up).

* The chassis is expressed in the *body frame*: origin at the centre of gravity,
  so roll and pitch rotate about the CG.  The ground is at ``z = -cg_height``.
* The wheel is expressed in the *wheel frame*: origin at the wheel centre, axle along +y.
* The cone stands on ``z = 0``.

Face colours are set on every part so that ``add_mesh_trimesh`` shows them; the
parts are also available one by one (``chassis_parts``) for translucent ghosts
drawn with ``add_mesh_simple``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

# Palette (RGB 0..255).
BODY_BLUE = (32, 96, 210)
DARK = (28, 28, 32)
CARBON = (45, 45, 52)
WING = (230, 230, 235)
RIM = (150, 152, 160)
SPOKE = (255, 190, 0)
TYRE = (22, 22, 22)
HELMET = (250, 210, 40)
CONE_ORANGE = (255, 110, 0)
CONE_WHITE = (245, 245, 245)

DEFAULT_GEOMETRY = {
    "wheelbase": 1.55,
    "track_front": 1.22,
    "track_rear": 1.18,
    "cg_to_front_axle": 0.82,
    "cg_height": 0.28,
    "wheel_radius": 0.23,
    "has_downforce": False,
}


@dataclass(frozen=True)
class Geometry:
    """Vehicle geometry, validated and with derived quantities."""

    wheelbase: float
    track_front: float
    track_rear: float
    a: float  # CG to front axle
    cg_height: float
    wheel_radius: float
    has_downforce: bool

    @property
    def b(self) -> float:
        """CG to rear axle."""
        return self.wheelbase - self.a

    @classmethod
    def from_dict(cls, geom: dict | None) -> "Geometry":
        g = dict(DEFAULT_GEOMETRY)
        if geom:
            g.update({k: v for k, v in geom.items() if v is not None})
        a = g.get("cg_to_front_axle", g.get("a"))
        out = cls(
            wheelbase=float(g["wheelbase"]),
            track_front=float(g["track_front"]),
            track_rear=float(g["track_rear"]),
            a=float(a),
            cg_height=float(g["cg_height"]),
            wheel_radius=float(g["wheel_radius"]),
            has_downforce=bool(g.get("has_downforce", False)),
        )
        for name in ("wheelbase", "track_front", "track_rear", "cg_height", "wheel_radius"):
            v = getattr(out, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"vehicle geometry: {name} must be a positive number, got {v!r}")
        if not (0.0 < out.a < out.wheelbase):
            raise ValueError(
                f"vehicle geometry: cg_to_front_axle must lie inside the wheelbase "
                f"(0 < a < {out.wheelbase}), got {out.a!r}"
            )
        return out

    def wheel_positions(self) -> np.ndarray:
        """(4, 3) static wheel-centre positions in the car (yaw) frame, order FL FR RL RR."""
        r = self.wheel_radius
        return np.array(
            [
                [self.a, +self.track_front / 2, r],
                [self.a, -self.track_front / 2, r],
                [-self.b, +self.track_rear / 2, r],
                [-self.b, -self.track_rear / 2, r],
            ]
        )


def _colored(mesh: trimesh.Trimesh, rgb) -> trimesh.Trimesh:
    mesh.visual.face_colors = np.array([*rgb, 255], dtype=np.uint8)
    return mesh


def _hull(points, rgb) -> trimesh.Trimesh:
    return _colored(trimesh.convex.convex_hull(np.asarray(points, dtype=float)), rgb)


def _section(x, hw, zb, zt, chamfer=0.25):
    """Eight points of a chamfered rectangular cross-section at station x."""
    c = chamfer * min(hw, (zt - zb) / 2)
    return [
        (x, -hw + c, zb), (x, hw - c, zb),
        (x, hw, zb + c), (x, hw, zt - c),
        (x, hw - c, zt), (x, -hw + c, zt),
        (x, -hw, zt - c), (x, -hw, zb + c),
    ]


def _box(extents, center, rgb) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(center)
    return _colored(m, rgb)


def chassis_parts(geometry: dict | Geometry | None) -> dict[str, trimesh.Trimesh]:
    """Named chassis parts (body frame, origin at CG): tub, nose, sidepods, cockpit,
    roll hoop, helmet, engine cover and, if ``has_downforce``, front and rear wings."""
    g = geometry if isinstance(geometry, Geometry) else Geometry.from_dict(geometry)
    wb, a, b, h, R = g.wheelbase, g.a, g.b, g.cg_height, g.wheel_radius
    track = min(g.track_front, g.track_rear)
    ground = -h
    clear = max(0.03, 0.18 * R)
    z0 = ground + clear  # floor
    H = max(0.30, 0.28 * wb)  # body height at the cockpit
    W = max(0.30, 0.42 * track)  # tub width
    nose_tip = a + max(0.35, 0.32 * wb)
    tail = -b - max(0.12, 0.10 * wb)

    parts: dict[str, trimesh.Trimesh] = {}
    # Monocoque/tub: from the tail to the front bulkhead, rising to the cockpit.
    xf = a * 0.55
    parts["tub"] = _hull(
        _section(tail, W * 0.38, z0, z0 + H * 0.55)
        + _section(-b * 0.35, W * 0.5, z0, z0 + H * 0.85)
        + _section(xf, W * 0.46, z0, z0 + H * 0.80),
        BODY_BLUE,
    )
    # Nose: tapers from the bulkhead to a low, narrow tip.
    parts["nose"] = _hull(
        _section(xf, W * 0.46, z0, z0 + H * 0.80)
        + _section(nose_tip, W * 0.12, z0 + 0.05 * H, z0 + H * 0.30),
        BODY_BLUE,
    )
    # Sidepods (radiator boxes), one each side of the tub.
    sp_w = max(0.10, 0.14 * track)
    sp_len = 0.45 * wb
    sp_x = -0.15 * wb
    for side, s in (("left", 1), ("right", -1)):
        y = s * (W * 0.5 + sp_w * 0.5 - 0.01)
        parts[f"sidepod_{side}"] = _hull(
            _section(sp_x - sp_len / 2, sp_w * 0.35, z0 + 0.02, z0 + H * 0.35)
            + _section(sp_x + sp_len / 2, sp_w * 0.5, z0 + 0.02, z0 + H * 0.50)
            + _section(sp_x + sp_len / 2 + 0.06, sp_w * 0.5, z0 + 0.04, z0 + H * 0.48),
            BODY_BLUE,
        ).apply_translation((0, y, 0))
    # Cockpit opening (dark inset on top of the tub) and the driver's helmet.
    ck_x = 0.08 * wb
    ck_len = 0.30 * wb
    parts["cockpit"] = _box(
        (ck_len, W * 0.62, 0.04), (ck_x, 0, z0 + H * 0.84), DARK
    )
    parts["helmet"] = _colored(
        trimesh.creation.icosphere(subdivisions=2, radius=0.11).apply_translation(
            (ck_x - ck_len * 0.30, 0, z0 + H * 0.95)
        ),
        HELMET,
    )
    # Main roll hoop behind the driver.
    hoop_x = ck_x - ck_len * 0.55
    parts["roll_hoop"] = _hull(
        [
            (hoop_x - 0.03, -W * 0.35, z0 + H * 0.8), (hoop_x + 0.03, -W * 0.35, z0 + H * 0.8),
            (hoop_x - 0.03, W * 0.35, z0 + H * 0.8), (hoop_x + 0.03, W * 0.35, z0 + H * 0.8),
            (hoop_x - 0.03, -W * 0.15, z0 + H * 1.30), (hoop_x + 0.03, -W * 0.15, z0 + H * 1.30),
            (hoop_x - 0.03, W * 0.15, z0 + H * 1.30), (hoop_x + 0.03, W * 0.15, z0 + H * 1.30),
        ],
        CARBON,
    )
    # Engine cover from the hoop to the tail.
    parts["engine_cover"] = _hull(
        _section(hoop_x, W * 0.22, z0 + H * 0.8, z0 + H * 1.15)
        + _section(tail + 0.05, W * 0.15, z0 + H * 0.5, z0 + H * 0.62),
        CARBON,
    )
    if g.has_downforce:
        fw_span = g.track_front + 2 * 0.45 * R
        fw_x = nose_tip - 0.06
        fw_z = ground + max(0.05, 0.12 * R)
        parts["front_wing"] = _box((0.30, fw_span, 0.025), (fw_x - 0.10, 0, fw_z), WING)
        parts["front_flap"] = _box((0.18, fw_span * 0.96, 0.02), (fw_x - 0.22, 0, fw_z + 0.06), WING)
        for s in (1, -1):
            parts[f"front_endplate_{s:+d}"] = _box(
                (0.36, 0.015, 0.14), (fw_x - 0.14, s * fw_span / 2, fw_z + 0.05), CARBON
            )
        rw_span = 0.85 * g.track_rear
        rw_x = tail - 0.18
        rw_z = ground + max(0.9, 1.05 * (h + H))
        parts["rear_wing"] = _box((0.40, rw_span, 0.03), (rw_x, 0, rw_z), WING)
        parts["rear_flap"] = _box((0.22, rw_span, 0.025), (rw_x - 0.06, 0, rw_z + 0.14), WING)
        for s in (1, -1):
            parts[f"rear_endplate_{s:+d}"] = _box(
                (0.55, 0.015, 0.36), (rw_x - 0.02, s * rw_span / 2, rw_z + 0.05), CARBON
            )
            parts[f"rear_pylon_{s:+d}"] = _box(
                (0.05, 0.02, rw_z - (z0 + H * 0.55)),
                (rw_x + 0.12, s * 0.12, (rw_z + z0 + H * 0.55) / 2),
                CARBON,
            )
    return parts


def chassis_mesh(geometry: dict | Geometry | None) -> trimesh.Trimesh:
    """The whole chassis as one coloured mesh (body frame, origin at the CG)."""
    return trimesh.util.concatenate(list(chassis_parts(geometry).values()))


def brake_light_mesh(geometry: dict | Geometry | None) -> trimesh.Trimesh:
    """A rain/brake light box at the tail of the car (body frame)."""
    g = geometry if isinstance(geometry, Geometry) else Geometry.from_dict(geometry)
    H = max(0.30, 0.28 * g.wheelbase)
    z0 = -g.cg_height + max(0.03, 0.18 * g.wheel_radius)
    tail = -g.b - max(0.12, 0.10 * g.wheelbase)
    return _box((0.04, 0.16, 0.07), (tail - 0.015, 0, z0 + H * 0.58), (255, 0, 0))


def tyre_mesh(geometry: dict | Geometry | None, sections: int = 40) -> trimesh.Trimesh:
    """Tyre (annulus) centred on the wheel centre, axle along +y."""
    g = geometry if isinstance(geometry, Geometry) else Geometry.from_dict(geometry)
    R = g.wheel_radius
    width = 0.85 * R
    m = trimesh.creation.annulus(r_min=0.64 * R, r_max=R, height=width, sections=sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    return _colored(m, TYRE)


def rim_mesh(geometry: dict | Geometry | None, n_spokes: int = 5) -> trimesh.Trimesh:
    """Rim: a grey barrel with ``n_spokes`` yellow spokes on both faces, so spin shows."""
    g = geometry if isinstance(geometry, Geometry) else Geometry.from_dict(geometry)
    R = g.wheel_radius
    width = 0.85 * R
    rot_y = trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0))
    barrel = trimesh.creation.annulus(r_min=0.52 * R, r_max=0.655 * R, height=width * 0.9, sections=32)
    barrel.apply_transform(rot_y)
    parts = [_colored(barrel, RIM)]
    hub = trimesh.creation.cylinder(radius=0.16 * R, height=width * 0.96, sections=16)
    hub.apply_transform(rot_y)
    parts.append(_colored(hub, DARK))
    for k in range(n_spokes):
        ang = 2 * np.pi * k / n_spokes
        for s in (1, -1):  # both faces
            spoke = trimesh.creation.box(extents=(0.40 * R, 0.05 * R, 0.11 * R))
            spoke.apply_translation((0.34 * R, s * (width * 0.47), 0))
            spoke.apply_transform(trimesh.transformations.rotation_matrix(ang, (0, 1, 0)))
            parts.append(_colored(spoke, SPOKE))
    # One white valve/marker block so the rotation angle is readable even at low speed.
    marker = trimesh.creation.box(extents=(0.10 * R, width * 1.0, 0.10 * R))
    marker.apply_translation((0, 0, 0.58 * R))
    parts.append(_colored(marker, (255, 255, 255)))
    return trimesh.util.concatenate(parts)


def wheel_mesh(geometry: dict | Geometry | None) -> trimesh.Trimesh:
    """Tyre + rim in one mesh (wheel frame, axle along +y)."""
    return trimesh.util.concatenate([tyre_mesh(geometry), rim_mesh(geometry)])


def cone_mesh(height: float = 0.325, base: float = 0.228) -> trimesh.Trimesh:
    """A traffic cone (orange with a white band) standing on z = 0."""
    r = base / 2 * 0.85
    body = trimesh.creation.cone(radius=r, height=height, sections=16)
    band = trimesh.creation.cylinder(radius=r * 0.55, height=height * 0.12, sections=16)
    band.apply_translation((0, 0, height * 0.52))
    foot = trimesh.creation.box(extents=(base, base, 0.02))
    foot.apply_translation((0, 0, 0.01))
    return trimesh.util.concatenate(
        [_colored(body, CONE_ORANGE), _colored(band, CONE_WHITE), _colored(foot, CONE_ORANGE)]
    )
