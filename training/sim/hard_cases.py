"""The hard cases of real cells as named, seeded sets of rendered scenes: clipped depth, dark
walls, rims out of view, heaps, tapered totes filling the view, other sizes, trays, flat
surfaces, two bins, a divided bin given as a mesh. The localization benchmark and the tests
draw their scenes from here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from training.sim.render import BinGeometry, DepthNoise, RenderedScene, SceneSetup, render_bin_scene

_Recipe = Callable[[np.random.Generator], dict]


def _plain(rng: np.random.Generator) -> dict:
    return {}


def _clipped(rng: np.random.Generator) -> dict:
    return {
        "setup": SceneSetup(distance_m=(0.7, 1.1), clip_below_rim_m=float(rng.uniform(0.005, 0.03)))
    }


def _dark_walls(rng: np.random.Generator) -> dict:
    return {
        "geometry": BinGeometry(color=(0.08, 0.08, 0.09), dark=float(rng.uniform(0.85, 1.0))),
        "noise": DepthNoise(dropout=0.05),
    }


def _one_side_out(rng: np.random.Generator) -> dict:
    return {"setup": SceneSetup(distance_m=(0.7, 0.9), aim_shift_m=(0.12, 0.2))}


def _two_sides_out(rng: np.random.Generator) -> dict:
    return {
        "setup": SceneSetup(distance_m=(0.7, 0.9), aim_shift_m=(0.12, 0.18), aim_at_corner=True)
    }


def _heaped(rng: np.random.Generator) -> dict:
    return {"num_objects": 15, "setup": SceneSetup(heap_objects=int(rng.integers(25, 40)))}


def _real_tote(rng: np.random.Generator) -> dict:
    """Like the cell of the real-cells issue: a dark tapered 0.60 x 0.46 m tote filling the
    view from about 0.8 m, depth clipped just below the rim, cluttered."""
    geometry = BinGeometry(
        length_m=0.6,
        width_m=0.46,
        height_m=float(rng.uniform(0.2, 0.28)),
        wall_m=0.004,
        taper_m=float(rng.uniform(0.015, 0.035)),
        color=(0.1, 0.1, 0.12),
        dark=float(rng.uniform(0.7, 0.95)),
    )
    setup = SceneSetup(
        distance_m=(0.65, 0.85),
        max_tilt_rad=np.radians(15),
        clip_below_rim_m=float(rng.uniform(0.005, 0.02)),
        heap_objects=int(rng.integers(0, 15)),
    )
    return {"geometry": geometry, "num_objects": 20, "setup": setup}


def _other_sizes(rng: np.random.Generator) -> dict:
    length = float(rng.uniform(0.3, 0.8))
    width = float(rng.uniform(0.2, min(0.6, length)))
    geometry = BinGeometry(
        length_m=length,
        width_m=width,
        height_m=float(rng.uniform(0.1, 0.3)),
        wall_m=float(rng.uniform(0.004, 0.02)),
    )
    distance = 1.2 * max(length, 0.5) + 0.3
    return {
        "geometry": geometry,
        "num_objects": int(8 * length * width / 0.24) + 2,
        "setup": SceneSetup(distance_m=(distance, distance + 0.4)),
    }


def _tray(rng: np.random.Generator) -> dict:
    geometry = BinGeometry(
        length_m=float(rng.uniform(0.35, 0.6)),
        width_m=float(rng.uniform(0.25, 0.4)),
        height_m=float(rng.uniform(0.03, 0.06)),
        wall_m=float(rng.uniform(0.003, 0.008)),
        floor_m=0.004,
    )
    return {
        "geometry": geometry,
        "num_objects": 6,
        "setup": SceneSetup(distance_m=(0.7, 1.1), tray=True),
    }


def _surface(rng: np.random.Generator) -> dict:
    geometry = BinGeometry(length_m=0.5, width_m=0.4, height_m=0.2)
    return {"geometry": geometry, "num_objects": 8, "setup": SceneSetup(surface=True)}


def _compartments(rng: np.random.Generator) -> dict:
    """A bin with a divider wall, which a cell describes by a mesh of its inner surfaces
    (`render.inner_surface_mesh`): no box model fits it."""
    geometry = BinGeometry(
        divider=(float(rng.uniform(-0.15, 0.15)), float(rng.uniform(0.08, 0.2))),
        taper_m=float(rng.choice([0.0, 0.02])),
    )
    return {"geometry": geometry, "num_objects": 6}


def _two_bins(rng: np.random.Generator) -> dict:
    return {
        "setup": SceneSetup(distance_m=(0.9, 1.3), second_bin_gap_m=float(rng.uniform(0.02, 0.1)))
    }


CONDITIONS: dict[str, _Recipe] = {
    "plain": _plain,
    "depth clipped below the rim": _clipped,
    "dark walls, heavy dropout": _dark_walls,
    "rim out of view on one side": _one_side_out,
    "rim out of view on two sides": _two_sides_out,
    "parts heaped above the rim": _heaped,
    "dark tapered tote filling the view, clipped": _real_tote,
    "other sizes, 0.3 x 0.2 to 0.8 x 0.6 m": _other_sizes,
    "shallow tray": _tray,
    "flat surface": _surface,
    "two bins side by side": _two_bins,
    "compartments, the bin given as a mesh": _compartments,
}
"""Each condition and how to draw a scene of it (the scene says its container kind)."""


def hard_case(condition: str, seed: int) -> RenderedScene:
    """The rendered scene number `seed` of a condition (deterministic)."""
    kwargs = CONDITIONS[condition](np.random.default_rng([seed, len(condition)]))
    return render_bin_scene(seed, **kwargs)
