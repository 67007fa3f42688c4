"""The part catalogue: rigid industrial-like parts built as compounds of convex primitives.

One description serves physics (each primitive is a MuJoCo geom, so concave parts are
compounds of convex pieces) and rendering (each primitive becomes a triangle mesh). Part
frames: origin near the centre of the part, metres. "known" parts train and test the models
(the paper's 37 references); "novel" parts, of other shape families or proportions, only test
generalization (its 15+ never-seen references); "calibration" parts, of families in neither,
only measure the pick rates the service promises for parts it has never seen (so that Test 2
stays a test of them).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

PrimitiveKind = Literal["box", "cylinder", "sphere", "capsule"]

STEEL, ALUMINIUM, BRASS, PLASTIC, CARDBOARD, RUBBER = 7850.0, 2700.0, 8500.0, 1150.0, 250.0, 1300.0


@dataclass(frozen=True)
class Primitive:
    """A convex solid in the part frame.

    `size`: box half-extents (x, y, z); cylinder and capsule (radius, half-length along z);
    sphere (radius,). `pos` metres, `quat` (w, x, y, z) rotation of the primitive.
    """

    kind: PrimitiveKind
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @property
    def volume_m3(self) -> float:
        if self.kind == "box":
            return 8.0 * self.size[0] * self.size[1] * self.size[2]
        if self.kind == "cylinder":
            return np.pi * self.size[0] ** 2 * 2.0 * self.size[1]
        if self.kind == "sphere":
            return 4.0 / 3.0 * np.pi * self.size[0] ** 3
        r, h = self.size
        return np.pi * r**2 * 2.0 * h + 4.0 / 3.0 * np.pi * r**3


@dataclass(frozen=True)
class Part:
    """One reference part: shape, material and appearance."""

    name: str
    family: str
    primitives: tuple[Primitive, ...]
    density_kg_m3: float
    color: tuple[float, float, float]
    texture: float = 0.0
    """Amplitude of a speckle texture on the albedo (0 = plain)."""
    metallic: bool = False
    """Shiny: structured light loses readings in its highlights."""

    @property
    def mass_kg(self) -> float:
        """From the primitives' volumes (overlaps counted twice: a few percent at most)."""
        return self.density_kg_m3 * sum(p.volume_m3 for p in self.primitives)

    @property
    def extent_m(self) -> tuple[float, float, float]:
        """Axis-aligned size in the part frame."""
        lo, hi = _bounds(self.primitives)
        return tuple(float(v) for v in hi - lo)

    @property
    def radius_m(self) -> float:
        """Radius of a sphere about the part origin that holds the whole part."""
        lo, hi = _bounds(self.primitives)
        return float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))))


def quat_about(axis: str, angle_rad: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation about a part axis."""
    q = Rotation.from_euler(axis, angle_rad).as_quat(scalar_first=True)
    return tuple(float(v) for v in q)


def quat_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (w, x, y, z)."""
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


def _half_extents(p: Primitive) -> np.ndarray:
    """Half-extents of the primitive in its own frame."""
    if p.kind == "box":
        return np.array(p.size)
    if p.kind == "sphere":
        return np.full(3, p.size[0])
    r, h = p.size
    return np.array([r, r, h + (r if p.kind == "capsule" else 0.0)])


def _bounds(primitives: tuple[Primitive, ...]) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in primitives:
        half = np.abs(quat_matrix(p.quat)) @ _half_extents(p)
        lo = np.minimum(lo, np.array(p.pos) - half)
        hi = np.maximum(hi, np.array(p.pos) + half)
    return lo, hi


# Shape builders: dimensions in metres, each returns the primitives of one part.


def box(lx: float, ly: float, lz: float) -> tuple[Primitive, ...]:
    return (Primitive("box", (lx / 2, ly / 2, lz / 2)),)


def plate_with_holes(
    lx: float, ly: float, t: float, holes: list[tuple[float, float]]
) -> tuple[Primitive, ...]:
    """A plate with square holes: `holes` as (x centre, side), all centred in y."""
    pieces, x = [], -lx / 2
    for cx, side in sorted(holes):
        a, b = cx - side / 2, cx + side / 2
        if a - x > 1e-6:
            pieces.append(Primitive("box", ((a - x) / 2, ly / 2, t / 2), ((a + x) / 2, 0.0, 0.0)))
        rest = (ly - side) / 2
        for sign in (-1, 1):
            pos = (cx, sign * (side / 2 + rest / 2), 0.0)
            pieces.append(Primitive("box", (side / 2, rest / 2, t / 2), pos))
        x = b
    if lx / 2 - x > 1e-6:
        pieces.append(Primitive("box", ((lx / 2 - x) / 2, ly / 2, t / 2), ((lx / 2 + x) / 2, 0, 0)))
    return tuple(pieces)


def cylinder(radius: float, length: float) -> tuple[Primitive, ...]:
    return (Primitive("cylinder", (radius, length / 2)),)


def ring(
    outer_d: float, inner_d: float, length: float, segments: int = 12
) -> tuple[Primitive, ...]:
    """A tube, ring or washer along z, as boxes around the axis."""
    thickness = (outer_d - inner_d) / 2
    mid = (outer_d + inner_d) / 4
    tangential = 2 * (outer_d / 2) * np.tan(np.pi / segments)
    pieces = []
    for i in range(segments):
        a = 2 * np.pi * i / segments
        pos = (mid * np.cos(a), mid * np.sin(a), 0.0)
        pieces.append(
            Primitive("box", (thickness / 2, tangential / 2, length / 2), pos, quat_about("z", a))
        )
    return tuple(pieces)


def profile(kind: str, length: float, a: float, b: float, t: float) -> tuple[Primitive, ...]:
    """Extruded profiles along x: L, T, U (channel), Z and I (beam); flange `a`, web `b`."""
    L = length / 2
    if kind == "L":
        return (
            Primitive("box", (L, a / 2, t / 2), (0.0, a / 2, t / 2)),
            Primitive("box", (L, t / 2, b / 2), (0.0, t / 2, b / 2)),
        )
    if kind == "T":
        return (
            Primitive("box", (L, a / 2, t / 2), (0.0, 0.0, b - t / 2)),
            Primitive("box", (L, t / 2, (b - t) / 2), (0.0, 0.0, (b - t) / 2)),
        )
    if kind == "U":
        return (
            Primitive("box", (L, a / 2, t / 2), (0.0, 0.0, t / 2)),
            Primitive("box", (L, t / 2, b / 2), (0.0, a / 2 - t / 2, b / 2)),
            Primitive("box", (L, t / 2, b / 2), (0.0, -a / 2 + t / 2, b / 2)),
        )
    if kind == "Z":
        return (
            Primitive("box", (L, a / 2, t / 2), (0.0, -a / 2 + t / 2, t / 2)),
            Primitive("box", (L, t / 2, b / 2), (0.0, 0.0, b / 2)),
            Primitive("box", (L, a / 2, t / 2), (0.0, a / 2 - t / 2, b - t / 2)),
        )
    return (  # I
        Primitive("box", (L, a / 2, t / 2), (0.0, 0.0, t / 2)),
        Primitive("box", (L, t / 2, (b - 2 * t) / 2), (0.0, 0.0, b / 2)),
        Primitive("box", (L, a / 2, t / 2), (0.0, 0.0, b - t / 2)),
    )


def bracket(lx: float, ly: float, lz: float, t: float, hole: float) -> tuple[Primitive, ...]:
    """An angle bracket: a base plate with a hole and an upright leg."""
    base = plate_with_holes(lx, ly, t, [(t / 2 + (lx - t) / 4, hole)])
    base = tuple(Primitive(p.kind, p.size, (p.pos[0], p.pos[1], t / 2), p.quat) for p in base)
    leg = Primitive("box", (t / 2, ly / 2, lz / 2), (-lx / 2 + t / 2, 0.0, lz / 2))
    return (*base, leg)


def hexagon(flat: float, height: float, z: float = 0.0) -> tuple[Primitive, ...]:
    """A hexagonal prism along z (bolt head) as three crossed boxes."""
    side = flat / np.sqrt(3)
    return tuple(
        Primitive("box", (side / 2, flat / 2, height / 2), (0.0, 0.0, z), quat_about("z", a))
        for a in (0.0, np.pi / 3, 2 * np.pi / 3)
    )


def bolt(diameter: float, length: float) -> tuple[Primitive, ...]:
    head_h, flat = 0.65 * diameter, 1.6 * diameter
    shaft = Primitive("cylinder", (diameter / 2, length / 2), (0.0, 0.0, head_h / 2 + length / 2))
    return (*hexagon(flat, head_h), shaft)


def nut(flat: float, hole: float, height: float) -> tuple[Primitive, ...]:
    """A hex nut: six boxes around the hole."""
    side = flat / np.sqrt(3)
    pieces = []
    for i in range(6):
        a = np.pi / 6 + i * np.pi / 3
        mid = (flat / 2 + hole / 2) / 2
        pos = (mid * np.cos(a), mid * np.sin(a), 0.0)
        half = ((flat - hole) / 4, side / 2 * 1.15, height / 2)
        pieces.append(Primitive("box", half, pos, quat_about("z", a)))
    return tuple(pieces)


def gear(outer_d: float, bore: float, width: float, teeth: int) -> tuple[Primitive, ...]:
    root = outer_d * 0.82
    body = ring(root, bore, width, segments=16)
    tooth = (outer_d - root) / 2
    pieces = []
    for i in range(teeth):
        a = 2 * np.pi * i / teeth
        r = root / 2 + tooth / 2 - 0.001
        pos = (r * np.cos(a), r * np.sin(a), 0.0)
        half = (tooth / 2 + 0.001, np.pi * root / teeth / 4, width / 2)
        pieces.append(Primitive("box", half, pos, quat_about("z", a)))
    return (*body, *pieces)


def elbow(radius: float, leg: float) -> tuple[Primitive, ...]:
    """A 90-degree pipe elbow: two legs meeting in a ball joint."""
    return (
        Primitive("cylinder", (radius, leg / 2), (leg / 2, 0.0, 0.0), quat_about("y", np.pi / 2)),
        Primitive("cylinder", (radius, leg / 2), (0.0, leg / 2, 0.0), quat_about("x", np.pi / 2)),
        Primitive("sphere", (radius,)),
    )


def tee(radius: float, run: float, branch: float) -> tuple[Primitive, ...]:
    return (
        Primitive("cylinder", (radius, run / 2), quat=quat_about("y", np.pi / 2)),
        Primitive(
            "cylinder", (radius, branch / 2), (0.0, branch / 2, 0.0), quat_about("x", np.pi / 2)
        ),
    )


def bottle(radius: float, height: float) -> tuple[Primitive, ...]:
    body_h, neck_r = 0.7 * height, 0.35 * radius
    return (
        Primitive("cylinder", (radius, body_h / 2), (0.0, 0.0, body_h / 2)),
        Primitive("cylinder", (0.7 * radius, 0.06 * height), (0.0, 0.0, body_h + 0.06 * height)),
        Primitive(
            "cylinder", (neck_r, 0.12 * height), (0.0, 0.0, body_h + 0.12 * height + 0.12 * height)
        ),
    )


def flange(outer_d: float, bore: float, t: float, hub_d: float, hub_h: float):
    return (
        *ring(outer_d, bore, t, segments=16),
        *(
            Primitive(p.kind, p.size, (p.pos[0], p.pos[1], t / 2 + hub_h / 2), p.quat)
            for p in ring(hub_d, bore, hub_h, segments=12)
        ),
    )


def hex_key(d: float, long: float, short: float) -> tuple[Primitive, ...]:
    return (
        Primitive("capsule", (d / 2, long / 2), (long / 2, 0.0, 0.0), quat_about("y", np.pi / 2)),
        Primitive("capsule", (d / 2, short / 2), (0.0, short / 2, 0.0), quat_about("x", np.pi / 2)),
    )


def pulley(outer_d: float, core_d: float, width: float) -> tuple[Primitive, ...]:
    t = width / 4
    return (
        Primitive("cylinder", (outer_d / 2, t / 2), (0.0, 0.0, -width / 2 + t / 2)),
        Primitive("cylinder", (core_d / 2, width / 2)),
        Primitive("cylinder", (outer_d / 2, t / 2), (0.0, 0.0, width / 2 - t / 2)),
    )


def cross(arm: float, w: float, t: float) -> tuple[Primitive, ...]:
    return (Primitive("box", (arm / 2, w / 2, t / 2)), Primitive("box", (w / 2, arm / 2, t / 2)))


def step_block(lx: float, ly: float, steps: int, step_h: float) -> tuple[Primitive, ...]:
    dx = lx / steps
    return tuple(
        Primitive(
            "box",
            (dx / 2, ly / 2, (i + 1) * step_h / 2),
            (-lx / 2 + dx * (i + 0.5), 0.0, (i + 1) * step_h / 2),
        )
        for i in range(steps)
    )


def knob(ball_r: float, stem_r: float, stem_l: float) -> tuple[Primitive, ...]:
    return (
        Primitive("sphere", (ball_r,)),
        Primitive("cylinder", (stem_r, stem_l / 2), (0.0, 0.0, -ball_r * 0.6 - stem_l / 2)),
    )


def star_knob(d: float, lobes: int, h: float) -> tuple[Primitive, ...]:
    core = Primitive("cylinder", (0.3 * d, h / 2))
    lobe_r = 0.14 * d
    arms = tuple(
        Primitive(
            "cylinder",
            (lobe_r, h / 2),
            ((d / 2 - lobe_r) * np.cos(a), (d / 2 - lobe_r) * np.sin(a), 0.0),
        )
        for a in 2 * np.pi * np.arange(lobes) / lobes
    )
    links = tuple(
        Primitive(
            "box",
            ((d / 2 - lobe_r) / 2, lobe_r * 0.8, h / 2),
            ((d / 2 - lobe_r) / 2 * np.cos(a), (d / 2 - lobe_r) / 2 * np.sin(a), 0.0),
            quat_about("z", a),
        )
        for a in 2 * np.pi * np.arange(lobes) / lobes
    )
    return (core, *arms, *links)


def shackle(d: float, inner_w: float, inner_l: float) -> tuple[Primitive, ...]:
    r = d / 2
    return (
        Primitive(
            "capsule", (r, inner_l / 2), (inner_w / 2 + r, 0.0, 0.0), quat_about("x", np.pi / 2)
        ),
        Primitive(
            "capsule", (r, inner_l / 2), (-inner_w / 2 - r, 0.0, 0.0), quat_about("x", np.pi / 2)
        ),
        Primitive(
            "capsule", (r, inner_w / 2 + r), (0.0, inner_l / 2, 0.0), quat_about("y", np.pi / 2)
        ),
        Primitive(
            "cylinder",
            (0.8 * r, inner_w / 2 + 2 * r),
            (0.0, -inner_l / 2 - r, 0.0),
            quat_about("y", np.pi / 2),
        ),
    )


def hinge(leaf: float, width: float, t: float, knuckle_r: float, open_rad: float):
    """A butt hinge opened to `open_rad` from flat: two leaves on a knuckle along y."""
    tilt = (np.pi - open_rad) / 2
    leaves = tuple(
        Primitive(
            "box",
            (leaf / 2, width / 2, t / 2),
            (
                side * (knuckle_r + leaf / 2) * np.cos(tilt),
                0.0,
                (knuckle_r + leaf / 2) * np.sin(tilt),
            ),
            quat_about("y", -side * tilt),
        )
        for side in (-1.0, 1.0)
    )
    return (*leaves, Primitive("cylinder", (knuckle_r, width / 2), quat=quat_about("x", np.pi / 2)))


def u_handle(span: float, height: float, d: float) -> tuple[Primitive, ...]:
    """A bar handle: a grip along x on two legs."""
    r = d / 2
    legs = tuple(
        Primitive("capsule", (r, height / 2), (side * span / 2, 0.0, height / 2))
        for side in (-1.0, 1.0)
    )
    grip = Primitive("capsule", (r, span / 2), (0.0, 0.0, height), quat_about("y", np.pi / 2))
    return (*legs, grip)


def caster(wheel_d: float, wheel_w: float, t: float) -> tuple[Primitive, ...]:
    """A castor: a wheel (axle along y) in a fork under a top plate."""
    r = wheel_d / 2
    wheel = Primitive("cylinder", (r, wheel_w / 2), quat=quat_about("x", np.pi / 2))
    cheeks = tuple(
        Primitive("box", (0.35 * r, t / 2, 0.75 * r), (0.0, side * (wheel_w / 2 + t), 0.3 * r))
        for side in (-1.0, 1.0)
    )
    plate = Primitive("box", (0.7 * r, wheel_w / 2 + 1.5 * t, t / 2), (0.0, 0.0, 1.05 * r + t / 2))
    return (wheel, *cheeks, plate)


def pipe_clamp(d: float, t: float, width: float, tab: float) -> tuple[Primitive, ...]:
    """A half-round pipe clamp with a flat tab each side."""
    half = tuple(p for p in ring(d + 2 * t, d, width, segments=16) if p.pos[1] >= -1e-9)
    up = Rotation.from_euler("x", np.pi / 2)  # the ring's axis from z to y: the arch stands up

    def stood_up(p: Primitive) -> Primitive:
        turned = (up * Rotation.from_quat(p.quat, scalar_first=True)).as_quat(scalar_first=True)
        return Primitive(p.kind, p.size, tuple(up.apply(p.pos).tolist()), tuple(turned.tolist()))

    spun = tuple(stood_up(p) for p in half)
    tabs = tuple(
        Primitive("box", (tab / 2, width / 2, t / 2), (side * (d / 2 + t + tab / 2), 0.0, t / 2))
        for side in (-1.0, 1.0)
    )
    return (*spun, *tabs)


def dumbbell(ball_r: float, bar_r: float, bar_l: float) -> tuple[Primitive, ...]:
    return (
        Primitive("cylinder", (bar_r, bar_l / 2), quat=quat_about("y", np.pi / 2)),
        *(Primitive("sphere", (ball_r,), (side * bar_l / 2, 0.0, 0.0)) for side in (-1.0, 1.0)),
    )


def square_frame(outer: float, bar: float, t: float) -> tuple[Primitive, ...]:
    """A flat square frame of four bars."""
    c = outer / 2 - bar / 2
    return (
        *(Primitive("box", (outer / 2, bar / 2, t / 2), (0.0, s * c, 0.0)) for s in (-1.0, 1.0)),
        *(Primitive("box", (bar / 2, c - bar / 2, t / 2), (s * c, 0.0, 0.0)) for s in (-1.0, 1.0)),
    )


def jack(arm: float, d: float) -> tuple[Primitive, ...]:
    """Three crossed round bars, one along each axis."""
    r = d / 2
    return (
        Primitive("capsule", (r, arm / 2 - r), quat=quat_about("y", np.pi / 2)),
        Primitive("capsule", (r, arm / 2 - r), quat=quat_about("x", np.pi / 2)),
        Primitive("capsule", (r, arm / 2 - r)),
    )


def lid(d: float, t: float, rim_h: float, rim_t: float) -> tuple[Primitive, ...]:
    """A round lid: a disc with a rim standing round its edge."""
    rim = tuple(
        Primitive(p.kind, p.size, (p.pos[0], p.pos[1], rim_h / 2), p.quat)
        for p in ring(d, d - 2 * rim_t, rim_h, segments=16)
    )
    return (Primitive("cylinder", (d / 2 - rim_t, t / 2), (0.0, 0.0, t / 2)), *rim)


def square_tube(side: float, wall: float, length: float) -> tuple[Primitive, ...]:
    """A square hollow section along x."""
    c = side / 2 - wall / 2
    return (
        *(
            Primitive("box", (length / 2, side / 2, wall / 2), (0.0, 0.0, s * c))
            for s in (-1.0, 1.0)
        ),
        *(
            Primitive("box", (length / 2, wall / 2, c - wall / 2), (0.0, s * c, 0.0))
            for s in (-1.0, 1.0)
        ),
    )


def battery(lx: float, ly: float, lz: float, terminal_r: float) -> tuple[Primitive, ...]:
    """A block battery with two round terminals on top."""
    return (
        Primitive("box", (lx / 2, ly / 2, lz / 2), (0.0, 0.0, lz / 2)),
        *(
            Primitive("cylinder", (terminal_r, terminal_r), (s * lx / 4, 0.0, lz + terminal_r))
            for s in (-1.0, 1.0)
        ),
    )


def clevis_pin(d: float, length: float, head_d: float, head_t: float) -> tuple[Primitive, ...]:
    return (
        Primitive("cylinder", (d / 2, length / 2), (0.0, 0.0, head_t + length / 2)),
        Primitive("cylinder", (head_d / 2, head_t / 2), (0.0, 0.0, head_t / 2)),
    )


def _part(name, family, prims, density, color, texture=0.0) -> Part:
    """A part whose frame origin is the centre of its bounding box."""
    lo, hi = _bounds(tuple(prims))
    centre = (lo + hi) / 2
    centred = tuple(
        Primitive(p.kind, p.size, tuple(float(v) for v in np.array(p.pos) - centre), p.quat)
        for p in prims
    )
    metallic = density in (STEEL, ALUMINIUM, BRASS)
    return Part(name, family, centred, density, color, texture, metallic)


GREY, DARK, ZINC, GOLD = (
    (0.62, 0.63, 0.65),
    (0.25, 0.25, 0.27),
    (0.75, 0.76, 0.72),
    (0.8, 0.65, 0.3),
)
KRAFT, RED, GREEN, BLUE = (0.72, 0.55, 0.36), (0.75, 0.15, 0.12), (0.2, 0.6, 0.25), (0.2, 0.35, 0.8)
ORANGE, WHITE, BLACK, YELLOW = (0.9, 0.5, 0.1), (0.9, 0.9, 0.88), (0.1, 0.1, 0.1), (0.9, 0.8, 0.15)


@cache
def catalogue() -> dict[str, tuple[Part, ...]]:
    """The three part sets, by name: "known" (37), "novel" (15) and "calibration" (12)."""
    mm = 0.001
    known = (
        _part("box-cube-40", "box", box(40 * mm, 40 * mm, 40 * mm), PLASTIC, RED),
        _part("box-flat-100", "box", box(100 * mm, 60 * mm, 25 * mm), CARDBOARD, KRAFT, 0.15),
        _part("box-long-160", "box", box(160 * mm, 50 * mm, 40 * mm), CARDBOARD, KRAFT, 0.15),
        _part("box-carton-120", "box", box(120 * mm, 90 * mm, 60 * mm), CARDBOARD, WHITE, 0.1),
        _part("block-steel-60", "box", box(60 * mm, 30 * mm, 20 * mm), STEEL, GREY, 0.05),
        _part(
            "plate-hole-100",
            "plate",
            plate_with_holes(100 * mm, 80 * mm, 8 * mm, [(0, 20 * mm)]),
            ALUMINIUM,
            ZINC,
        ),
        _part(
            "plate-2holes-140",
            "plate",
            plate_with_holes(140 * mm, 60 * mm, 6 * mm, [(-35 * mm, 16 * mm), (35 * mm, 16 * mm)]),
            STEEL,
            GREY,
        ),
        _part(
            "plate-square-80",
            "plate",
            plate_with_holes(80 * mm, 80 * mm, 10 * mm, [(0, 30 * mm)]),
            PLASTIC,
            BLUE,
        ),
        _part("rod-12x150", "rod", cylinder(6 * mm, 150 * mm), STEEL, GREY),
        _part("rod-20x120", "rod", cylinder(10 * mm, 120 * mm), ALUMINIUM, ZINC),
        _part("rod-8x80", "rod", cylinder(4 * mm, 80 * mm), BRASS, GOLD),
        _part("tube-40x100", "tube", ring(40 * mm, 32 * mm, 100 * mm), PLASTIC, WHITE),
        _part("tube-30x60", "tube", ring(30 * mm, 22 * mm, 60 * mm), STEEL, GREY),
        _part("tube-60x40", "tube", ring(60 * mm, 50 * mm, 40 * mm), PLASTIC, ORANGE),
        _part(
            "profile-L-200",
            "profile",
            profile("L", 200 * mm, 30 * mm, 30 * mm, 4 * mm),
            ALUMINIUM,
            ZINC,
        ),
        _part(
            "profile-L-120",
            "profile",
            profile("L", 120 * mm, 40 * mm, 25 * mm, 5 * mm),
            STEEL,
            DARK,
        ),
        _part(
            "profile-L-80",
            "profile",
            profile("L", 80 * mm, 20 * mm, 20 * mm, 3 * mm),
            ALUMINIUM,
            ZINC,
        ),
        _part(
            "profile-T-150",
            "profile",
            profile("T", 150 * mm, 40 * mm, 30 * mm, 4 * mm),
            ALUMINIUM,
            ZINC,
        ),
        _part(
            "profile-T-100",
            "profile",
            profile("T", 100 * mm, 30 * mm, 30 * mm, 5 * mm),
            STEEL,
            GREY,
        ),
        _part(
            "profile-U-180",
            "profile",
            profile("U", 180 * mm, 40 * mm, 25 * mm, 4 * mm),
            ALUMINIUM,
            ZINC,
        ),
        _part(
            "profile-U-100",
            "profile",
            profile("U", 100 * mm, 50 * mm, 30 * mm, 5 * mm),
            PLASTIC,
            GREEN,
        ),
        _part(
            "bracket-60",
            "bracket",
            bracket(60 * mm, 40 * mm, 50 * mm, 5 * mm, 10 * mm),
            STEEL,
            DARK,
        ),
        _part(
            "bracket-90",
            "bracket",
            bracket(90 * mm, 50 * mm, 40 * mm, 4 * mm, 14 * mm),
            ALUMINIUM,
            ZINC,
        ),
        _part("bolt-M8x40", "bolt", bolt(8 * mm, 40 * mm), STEEL, ZINC),
        _part("bolt-M10x60", "bolt", bolt(10 * mm, 60 * mm), STEEL, DARK),
        _part("bolt-M12x80", "bolt", bolt(12 * mm, 80 * mm), STEEL, ZINC),
        _part("nut-M12", "nut", nut(19 * mm, 12 * mm, 10 * mm), STEEL, ZINC),
        _part("nut-M20", "nut", nut(30 * mm, 20 * mm, 16 * mm), STEEL, DARK),
        _part("washer-24", "washer", ring(24 * mm, 13 * mm, 2.5 * mm, 12), STEEL, ZINC),
        _part("washer-40", "washer", ring(40 * mm, 21 * mm, 3 * mm, 16), STEEL, ZINC),
        _part("ring-bearing-60", "ring", ring(60 * mm, 40 * mm, 15 * mm, 16), STEEL, GREY),
        _part("ring-seal-80", "ring", ring(80 * mm, 66 * mm, 8 * mm, 16), RUBBER, BLACK),
        _part("gear-60", "gear", gear(60 * mm, 12 * mm, 15 * mm, 18), STEEL, GREY),
        _part("gear-90", "gear", gear(90 * mm, 20 * mm, 12 * mm, 24), PLASTIC, WHITE),
        _part("elbow-25", "elbow", elbow(12.5 * mm, 60 * mm), PLASTIC, GREY, 0.05),
        _part("elbow-40", "elbow", elbow(20 * mm, 80 * mm), PLASTIC, ORANGE),
        _part("bottle-60", "bottle", bottle(30 * mm, 160 * mm), PLASTIC, GREEN, 0.05),
    )
    novel = (
        _part("beam-I-160", "beam", profile("I", 160 * mm, 40 * mm, 50 * mm, 5 * mm), STEEL, DARK),
        _part(
            "beam-I-90", "beam", profile("I", 90 * mm, 30 * mm, 30 * mm, 4 * mm), ALUMINIUM, ZINC
        ),
        _part(
            "profile-Z-140",
            "profile-z",
            profile("Z", 140 * mm, 30 * mm, 40 * mm, 4 * mm),
            STEEL,
            GREY,
        ),
        _part(
            "flange-90", "flange", flange(90 * mm, 30 * mm, 10 * mm, 50 * mm, 15 * mm), STEEL, GREY
        ),
        _part(
            "flange-60", "flange", flange(60 * mm, 20 * mm, 8 * mm, 36 * mm, 10 * mm), PLASTIC, RED
        ),
        _part("hexkey-8", "hex-key", hex_key(8 * mm, 110 * mm, 35 * mm), STEEL, BLACK),
        _part("hexkey-5", "hex-key", hex_key(5 * mm, 80 * mm, 25 * mm), STEEL, DARK),
        _part("pulley-70", "pulley", pulley(70 * mm, 40 * mm, 24 * mm), ALUMINIUM, ZINC),
        _part("cross-100", "cross", cross(100 * mm, 25 * mm, 12 * mm), PLASTIC, YELLOW),
        _part(
            "step-block-90",
            "step-block",
            step_block(90 * mm, 50 * mm, 3, 15 * mm),
            PLASTIC,
            BLUE,
            0.1,
        ),
        _part("knob-ball-35", "knob", knob(17.5 * mm, 6 * mm, 30 * mm), PLASTIC, BLACK),
        _part("tee-30", "tee", tee(15 * mm, 100 * mm, 50 * mm), PLASTIC, WHITE),
        _part("puck-90x25", "puck", cylinder(45 * mm, 25 * mm), RUBBER, BLACK, 0.1),
        _part("shackle-12", "shackle", shackle(12 * mm, 30 * mm, 50 * mm), STEEL, GOLD),
        _part("knob-star-60", "star-knob", star_knob(60 * mm, 5, 20 * mm), PLASTIC, RED),
    )
    calibration = (
        _part("hinge-60", "hinge", hinge(30 * mm, 60 * mm, 2.5 * mm, 4 * mm, 2.4), STEEL, ZINC),
        _part("handle-U-120", "handle", u_handle(120 * mm, 40 * mm, 10 * mm), ALUMINIUM, DARK),
        _part("caster-50", "caster", caster(50 * mm, 20 * mm, 3 * mm), RUBBER, GREY),
        _part(
            "clamp-pipe-40",
            "pipe-clamp",
            pipe_clamp(40 * mm, 3 * mm, 20 * mm, 18 * mm),
            STEEL,
            GREY,
        ),
        _part("dumbbell-90", "dumbbell", dumbbell(14 * mm, 5 * mm, 90 * mm), STEEL, BLACK),
        _part("frame-square-90", "frame", square_frame(90 * mm, 12 * mm, 8 * mm), PLASTIC, BLUE),
        _part("jack-60", "jack", jack(60 * mm, 12 * mm), PLASTIC, ORANGE),
        _part("lid-round-100", "lid", lid(100 * mm, 4 * mm, 18 * mm, 3 * mm), PLASTIC, WHITE, 0.05),
        _part("bar-hex-150", "bar-hex", hexagon(22 * mm, 150 * mm), ALUMINIUM, ZINC),
        _part(
            "tube-square-120", "tube-square", square_tube(30 * mm, 2.5 * mm, 120 * mm), STEEL, DARK
        ),
        _part(
            "battery-70",
            "battery",
            battery(70 * mm, 45 * mm, 50 * mm, 6 * mm),
            PLASTIC,
            YELLOW,
            0.1,
        ),
        _part("pin-clevis-70", "pin", clevis_pin(12 * mm, 70 * mm, 20 * mm, 4 * mm), BRASS, GOLD),
    )
    return {"known": known, "novel": novel, "calibration": calibration}


def part_set(name: str) -> tuple[Part, ...]:
    """The parts of set `name` ("known", "novel" or "calibration")."""
    sets = catalogue()
    if name not in sets:
        raise ValueError(f"unknown part set {name!r}: expected one of {sorted(sets)}")
    return sets[name]
