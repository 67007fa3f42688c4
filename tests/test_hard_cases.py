"""The hard cases of real cells (training.sim.hard_cases): the renderer makes them, bin
localization finds the bin or says it may be wrong, a flat surface works end to end over HTTP
and gRPC, and no grasp lands on the support."""

from __future__ import annotations

import numpy as np
import pytest
from test_localization import pose_error

from service.api.schemas import DetectOptions
from service.client import GraspdClient
from service.core.config import SUPPORT_CLEARANCE_M, LocalizationConfig
from service.core.errors import BIN_FIT_SUSPECT, BinNotFoundError
from service.core.geometry import invert, make_transform, rotation_z, transform_points
from service.core.scene import PosePrior, Scene, load_scene, write_scene
from service.grasping.detector import pose_matrix
from service.perception.localization.localize import judge, localize_bin
from service.perception.localization.quality import fit_quality
from service.perception.localization.surface import localize_surface
from service.perception.pipeline import depth_to_points, fuse_views
from training.sim.hard_cases import CONDITIONS, hard_case
from training.sim.render import BinGeometry, box_mesh, render_bin_scene, render_view


def localize(rendered, size=None):
    scene = rendered.scene
    cloud = fuse_views(scene.views, 4.0)
    size = scene.bin_size_m if size is None else size
    return localize_bin(cloud.points, cloud.view_ids, scene.views, size)


def points_bin(rendered) -> np.ndarray:
    points, _ = depth_to_points(rendered.scene.views[0], 4.0)
    return transform_points(invert(rendered.T_world_bin), points)


def test_every_condition_renders_deterministically():
    for name in CONDITIONS:
        a, b = hard_case(name, 3), hard_case(name, 3)
        np.testing.assert_array_equal(a.scene.views[0].depth_m, b.scene.views[0].depth_m)
        assert (a.scene.views[0].depth_m > 0).mean() > 0.2, name


def test_the_renderer_makes_the_hard_cases():
    clipped = points_bin(hard_case("depth clipped below the rim", 0))
    outside = (np.abs(clipped[:, 0]) > 0.32) | (np.abs(clipped[:, 1]) > 0.22)
    assert not (outside & (clipped[:, 2] < 0.1)).any(), "the ground outside is clipped away"

    plain, dark = hard_case("plain", 0), hard_case("dark walls, heavy dropout", 0)
    on_walls = []
    for r in (plain, dark):
        p = points_bin(r)
        beyond = np.abs(p[:, :2]) - [0.3, 0.2]
        wall = (beyond.max(axis=1) > -0.004) & (beyond.max(axis=1) < 0.016)
        on_walls.append((wall & (p[:, 2] > 0.02) & (p[:, 2] < 0.22)).sum())
    assert on_walls[1] < 0.6 * on_walls[0]

    tote = hard_case("dark tapered tote filling the view, clipped", 0)
    assert tote.geometry.taper_m > 0.01
    cut = [hard_case("rim out of view on one side", s).opening_in_view for s in range(4)]
    assert min(cut) < 0.95
    surface = hard_case("flat surface", 0)
    assert surface.scene.container == "surface"
    z = points_bin(surface)[:, 2]
    assert np.median(z[z < 0.01]) == pytest.approx(0.0, abs=0.001), "the parts' support at z = 0"


@pytest.mark.parametrize(
    "name",
    [
        "depth clipped below the rim",
        "dark walls, heavy dropout",
        "rim out of view on one side",
        "parts heaped above the rim",
        "shallow tray",
        "two bins side by side",
        "dark tapered tote filling the view, clipped",
    ],
)
def test_hard_cases_localize(name):
    for seed in (1, 2):
        rendered = hard_case(name, seed)
        fit = localize(rendered)
        metres, degrees = pose_error(fit.T_world_bin, rendered.T_world_bin)
        assert metres <= 0.01 and degrees <= 1.0, (seed, metres, degrees)


def test_a_tapered_totes_lean_is_measured():
    """Within 2 degrees (0.035 m per m): over the 6 cm wall band the model then departs from
    the wall by 2 mm at most."""
    for seed in (0, 1):
        rendered = hard_case("dark tapered tote filling the view, clipped", seed)
        lean = rendered.geometry.taper_m / rendered.geometry.height_m
        assert localize(rendered).wall_slope == pytest.approx(lean, abs=0.035)
    assert localize(hard_case("plain", 0)).wall_slope < 0.02


def test_a_bin_with_one_end_out_of_view_does_not_slide():
    """Seed 29: one end out of view, the other's wall seen edge-on; no fitted data faces along
    the bin's length, and ICP alone slid the bin 14 cm along it."""
    rendered = hard_case("rim out of view on one side", 29)
    metres, degrees = pose_error(localize(rendered).T_world_bin, rendered.T_world_bin)
    assert metres <= 0.01 and degrees <= 1.0


def test_a_bin_placed_beside_the_real_one_is_doubted():
    """The real bin's rim on one side, the ground seen past the rest: a doubt, and the
    confidence halved."""
    rendered = hard_case("plain", 0)
    config = LocalizationConfig()
    beside = rendered.T_world_bin @ make_transform(np.eye(3), [0.0, 0.415, 0.0])
    size = rendered.scene.bin_size_m
    check = fit_quality(beside, size, rendered.scene.views, config)
    confidence, doubts = judge(check, config)
    assert check.worst_side is not None and check.worst_side[1] < 0.5
    assert any("see past its rim" in d for d in doubts)
    assert confidence <= 0.5 * min(check.parts.values())
    right = fit_quality(rendered.T_world_bin, size, rendered.scene.views, config)
    assert judge(right, config)[1] == []


def test_near_a_cells_prior_and_beyond_its_window():
    rendered = hard_case("dark tapered tote filling the view, clipped", 2)
    scene = rendered.scene
    cloud = fuse_views(scene.views, 4.0)
    moved = rendered.T_world_bin @ make_transform(rotation_z(np.radians(1.5)), [0.015, -0.01, 0])
    fit = localize_bin(
        cloud.points, cloud.view_ids, scene.views, scene.bin_size_m,
        prior=PosePrior(moved, 0.05, np.radians(5)),
    )  # fmt: skip
    metres, degrees = pose_error(fit.T_world_bin, rendered.T_world_bin)
    assert metres <= 0.01 and degrees <= 1.0 and not fit.suspect
    away = rendered.T_world_bin @ make_transform(np.eye(3), [0.25, 0.0, 0.0])
    with pytest.raises(BinNotFoundError, match="window"):
        localize_bin(
            cloud.points, cloud.view_ids, scene.views, scene.bin_size_m,
            prior=PosePrior(away, 0.05, np.radians(5)),
        )  # fmt: skip


def test_the_real_cells_tote_is_never_silently_wrong():
    """The dark tapered tote filling the view is the hardest set: whatever the answer, a pose
    off by more than 2 cm or 2 degrees comes with a bin_fit_suspect warning or a refusal."""
    for seed in range(4):
        rendered = hard_case("dark tapered tote filling the view, clipped", seed)
        try:
            fit = localize(rendered)
        except BinNotFoundError:
            continue
        metres, degrees = pose_error(fit.T_world_bin, rendered.T_world_bin)
        if metres > 0.02 or degrees > 2:
            assert fit.suspect and fit.warnings[0].startswith(BIN_FIT_SUSPECT), seed


def test_a_pocket_among_parts_is_not_a_bin():
    """A size that fits a pocket formed by parts, not the bin around it: refused or suspect."""
    rendered = hard_case("parts heaped above the rim", 4)
    try:
        fit = localize(rendered, size=(0.25, 0.2, 0.23))
    except BinNotFoundError:
        return
    assert fit.suspect


def test_confidence_separates_a_sure_fit():
    fit = localize(hard_case("plain", 0))
    assert fit.confidence > LocalizationConfig().suspect_confidence and not fit.suspect
    assert not any(w.startswith(BIN_FIT_SUSPECT) for w in fit.warnings)


def test_a_flat_surface_under_a_rough_prior():
    rendered = hard_case("flat surface", 1)
    prior = rendered.T_world_bin.copy()
    prior[:3, 3] += 0.04 * prior[:3, 2]
    cloud = fuse_views(rendered.scene.views, 4.0)
    fit = localize_surface(
        cloud.points, rendered.scene.views, rendered.scene.bin_size_m, prior, LocalizationConfig()
    )
    metres, degrees = pose_error(fit.T_world_bin, rendered.T_world_bin)
    assert metres < 0.003 and degrees < 0.5
    assert not fit.suspect and fit.size_m[:2] == (0.5, 0.4)


def test_a_surface_without_a_prior_faces_up_and_says_how_it_was_framed():
    rendered = hard_case("flat surface", 3)
    scene = rendered.scene
    cloud = fuse_views(scene.views, 4.0)
    fit = localize_surface(
        cloud.points, scene.views, (None, None, None), None, LocalizationConfig()
    )
    assert fit.T_world_bin[:3, 2] @ rendered.T_world_bin[:3, 2] > 0.9999
    assert fit.measured == (True, True, True)
    assert any("no workspace pose given" in w for w in fit.warnings)


@pytest.mark.slow
def test_surface_and_tray_end_to_end_over_http_and_grpc(server, tmp_path):
    for name in ("flat surface", "shallow tray"):
        rendered = hard_case(name, 2)
        folder = write_scene(tmp_path / name.replace(" ", "-"), rendered.scene)
        assert load_scene(folder).container == rendered.scene.container
        options = DetectOptions(top_k=5)
        over_http = GraspdClient(f"http://127.0.0.1:{server.http_port}").detect(folder, options)
        with GraspdClient(f"grpc://127.0.0.1:{server.grpc_port}") as client:
            over_grpc = client.detect(folder, options)
        strip = {"request_id", "timings_ms"}
        assert over_http.model_dump(exclude=strip) == over_grpc.model_dump(exclude=strip)
        assert over_http.grasps and over_http.bin.localized, name
        assert over_http.bin.confidence is not None
        T = pose_matrix(over_http.bin.pose_world)
        assert T[:3, 2] @ rendered.T_world_bin[:3, 2] > 0.999
        assert all(g.contact_bin.z > SUPPORT_CLEARANCE_M for g in over_http.grasps)


def test_no_grasp_on_the_floor_of_an_empty_bin(server, tmp_path):
    """An empty bin: every candidate is floor, so nothing is returned (and the answer says so)."""
    rendered = render_bin_scene(7, num_objects=0)
    folder = write_scene(tmp_path / "empty", rendered.scene)
    response = GraspdClient(f"http://127.0.0.1:{server.http_port}").detect(folder)
    assert all(g.contact_bin.z > SUPPORT_CLEARANCE_M for g in response.grasps)
    assert not [g for g in response.grasps if g.end_effector == "suction"]
    assert any("no suction grasp" in w for w in response.warnings)


def test_a_thin_part_lying_flat_stays_pickable(server, tmp_path):
    """A 6 mm plate alone on the floor: above the support clearance, so it is picked."""
    rendered = render_bin_scene(5, geometry=BinGeometry(), num_objects=0)
    plate = box_mesh((0.12, 0.08, 0.006), rendered.T_world_bin @ _lift(0.003), (0.8, 0.6, 0.2))
    views = [
        render_view([*rendered.meshes, plate], v.K, v.T_world_camera, 640, 480)
        for v in rendered.scene.views
    ]
    scene = Scene(views=views, bin_size_m=rendered.scene.bin_size_m)
    folder = write_scene(tmp_path / "plate", scene)
    response = GraspdClient(f"http://127.0.0.1:{server.http_port}").detect(folder)
    suction = [g for g in response.grasps if g.end_effector == "suction"]
    assert suction and all(abs(g.contact_bin.z - 0.006) < 0.003 for g in suction)


def _lift(z: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = z
    return T


def test_the_surface_fit_is_deterministic():
    """The same scene gives the same answer (HTTP and gRPC answers are compared exactly)."""
    rendered = hard_case("flat surface", 2)
    cloud = fuse_views(rendered.scene.views, 4.0)
    poses = [
        localize_surface(
            cloud.points, rendered.scene.views, (None, None, None), None, LocalizationConfig()
        ).T_world_bin
        for _ in range(3)
    ]
    assert all(np.array_equal(poses[0], T) for T in poses)
