"""Scene format v1: valid scenes load; every malformed case names the file, field and problem."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from service.core.errors import SceneError
from service.core.scene import load_scene, write_scene


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory, rendered) -> Path:
    """A valid one-view scene folder at 160 x 120."""
    folder = tmp_path_factory.mktemp("scene") / "valid"
    write_scene(
        folder,
        rendered(3, image_size=(160, 120), world_is_camera=True).scene,
        {"reference": {"note": "x"}},
    )
    return folder


@pytest.fixture
def scene_dir(small_scene, tmp_path) -> Path:
    """A fresh copy of the valid scene to break."""
    folder = tmp_path / "scene"
    shutil.copytree(small_scene, folder)
    return folder


def edit_json(folder: Path, change) -> None:
    path = folder / "scene.json"
    content = json.loads(path.read_text())
    change(content)
    path.write_text(json.dumps(content))


def png_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def test_valid_scene_loads(small_scene):
    scene = load_scene(small_scene)
    view = scene.views[0]
    assert view.color.shape == (120, 160, 3) and view.color.dtype == np.uint8
    assert view.depth_m.shape == (120, 160) and view.depth_m.dtype == np.float32
    assert 0.5 < np.median(view.depth_m[view.depth_m > 0]) < 2.0
    assert scene.bin_size_m == (0.6, 0.4, 0.23)
    assert "reference" in scene.extra


def test_npy_depth_hxwx1_and_jpeg_colour_load(scene_dir):
    scene = load_scene(scene_dir)
    np.save(scene_dir / "depth.npy", scene.views[0].depth_m[:, :, None])
    Image.fromarray(scene.views[0].color).save(scene_dir / "color.jpg", quality=90)

    def change(c):
        c["views"][0]["depth"] = "depth.npy"
        c["views"][0]["color"] = "color.jpg"

    edit_json(scene_dir, change)
    loaded = load_scene(scene_dir)
    np.testing.assert_array_equal(loaded.views[0].depth_m, scene.views[0].depth_m)


def test_world_is_first_camera_without_extrinsics(small_scene):
    assert np.array_equal(load_scene(small_scene).views[0].T_world_camera, np.eye(4))


def set_view(key, value):
    def change(c):
        c["views"][0][key] = value

    return change


def set_intrinsic(key, value):
    def change(c):
        c["views"][0]["intrinsics"][key] = value

    return change


def delete(*path):
    def change(c):
        target = c
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return change


def set_key(key, value):
    def change(c):
        c[key] = value

    return change


JSON_CASES = {
    "wrong format": (set_key("format", "scene/v2"), ["format", "scene/v1"]),
    "no views": (set_key("views", []), ["views", "at least 1"]),
    "views not a list": (set_key("views", {"a": 1}), ["views"]),
    "missing intrinsics": (delete("views", 0, "intrinsics"), ["views[0].intrinsics", "required"]),
    "missing fx": (delete("views", 0, "intrinsics", "fx"), ["views[0].intrinsics.fx", "required"]),
    "negative fx": (set_intrinsic("fx", -500.0), ["views[0].intrinsics.fx", "greater than 0"]),
    "fx a string": (set_intrinsic("fx", "wide"), ["views[0].intrinsics.fx"]),
    "3x3 extrinsics": (
        set_view("camera_to_world", np.eye(3).tolist()),
        ["views[0].camera_to_world", "4x4"],
    ),
    "non-rigid extrinsics": (
        set_view("camera_to_world", (2 * np.eye(4)).tolist()),
        ["views[0].camera_to_world", "rigid"],
    ),
    "ragged extrinsics": (
        set_view("camera_to_world", [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
        ["camera_to_world"],
    ),
    "path outside folder": (
        set_view("depth", "../../etc/passwd"),
        ["views[0].depth", "inside the scene folder"],
    ),
    "absolute path": (set_view("color", "/tmp/x.png"), ["views[0].color"]),
    "negative bin length": (set_key("bin", {"length_m": -0.6}), ["bin.length_m"]),
    "non-rigid bin pose": (set_key("bin_pose", [[1, 0, 0, 0]] * 4), ["bin_pose", "rigid"]),
    "no depth unit for PNG depth": (delete("depth_unit_m"), ["depth_unit_m", "required"]),
}


@pytest.mark.parametrize("case", JSON_CASES)
def test_malformed_scene_json(scene_dir, case):
    change, expected = JSON_CASES[case]
    edit_json(scene_dir, change)
    with pytest.raises(SceneError) as info:
        load_scene(scene_dir)
    message = str(info.value)
    for text in expected:
        assert text in message, message


def test_non_finite_intrinsics(scene_dir):
    path = scene_dir / "scene.json"
    path.write_text(path.read_text().replace('"fx": ', '"fx": NaN, "_fx": ', 1))
    with pytest.raises(SceneError, match=r"views\[0\]\.intrinsics\.fx"):
        load_scene(scene_dir)


def test_implausible_intrinsics(scene_dir):
    edit_json(scene_dir, set_intrinsic("cx", 5000.0))
    with pytest.raises(SceneError, match=r"principal point .* outside the 160x120 image"):
        load_scene(scene_dir)
    edit_json(scene_dir, set_intrinsic("cx", 80.0))
    edit_json(scene_dir, set_intrinsic("fy", 1e7))
    with pytest.raises(SceneError, match=r"fy=1e\+07 px is implausible"):
        load_scene(scene_dir)


def test_several_views_need_extrinsics(scene_dir):
    def change(c):
        c["views"].append(dict(c["views"][0]))

    edit_json(scene_dir, change)
    with pytest.raises(SceneError, match=r"views \[0, 1\] have no camera_to_world"):
        load_scene(scene_dir)


def test_missing_folder_and_scene_json(tmp_path):
    with pytest.raises(SceneError, match=r"no scene\.json"):
        load_scene(tmp_path / "nowhere")
    with pytest.raises(SceneError, match=r"no scene\.json"):
        load_scene(tmp_path)


@pytest.mark.parametrize(
    "content,expected", [(b"{not json", "not valid JSON"), (b"[1, 2]", "expected a JSON object")]
)
def test_unparsable_scene_json(scene_dir, content, expected):
    (scene_dir / "scene.json").write_bytes(content)
    with pytest.raises(SceneError, match=expected):
        load_scene(scene_dir)


def test_missing_image_file(scene_dir):
    (scene_dir / "view.depth.png").unlink()
    with pytest.raises(SceneError, match=r"view\.depth\.png: file not found"):
        load_scene(scene_dir)


def image_case(scene_dir: Path, name: str, data: bytes) -> str:
    (scene_dir / name).write_bytes(data)
    with pytest.raises(SceneError) as info:
        load_scene(scene_dir)
    assert name in str(info.value)
    return str(info.value)


def test_size_mismatch(scene_dir):
    message = image_case(scene_dir, "view.color.png", png_bytes(np.zeros((60, 80, 3), np.uint8)))
    assert "80x60" in message and "160x120" in message and "pixel-aligned" in message


def test_depth_with_wrong_bit_depth(scene_dir):
    message = image_case(scene_dir, "view.depth.png", png_bytes(np.zeros((120, 160), np.uint8)))
    assert "16-bit" in message and "'L'" in message


def test_depth_in_colour(scene_dir):
    message = image_case(scene_dir, "view.depth.png", png_bytes(np.zeros((120, 160, 3), np.uint8)))
    assert "16-bit single-channel" in message


def test_colour_with_16_bit_depth(scene_dir):
    message = image_case(scene_dir, "view.color.png", png_bytes(np.zeros((120, 160), np.uint16)))
    assert "8-bit RGB" in message


@pytest.mark.parametrize(
    "name,data", [("view.color.png", b"\x89PNG broken"), ("view.depth.png", b"GIF89a....")]
)
def test_undecodable_images(scene_dir, name, data):
    assert "not a decodable image" in image_case(scene_dir, name, data)


def test_npy_depth_cases(scene_dir):
    edit_json(scene_dir, set_view("depth", "depth.npy"))

    def npy(array, allow_pickle=False) -> bytes:
        buffer = io.BytesIO()
        np.save(buffer, array, allow_pickle=allow_pickle)
        return buffer.getvalue()

    assert "dtype uint16" in image_case(
        scene_dir, "depth.npy", npy(np.zeros((120, 160), np.uint16))
    )
    assert "HxW or HxWx1" in image_case(
        scene_dir, "depth.npy", npy(np.zeros((120, 160, 3), np.float32))
    )
    pickled = npy(np.array([{"evil": 1}], dtype=object), allow_pickle=True)
    assert "would need unpickling: refused" in image_case(scene_dir, "depth.npy", pickled)
    assert "not a readable .npy" in image_case(scene_dir, "depth.npy", b"\x93NUMPY garbage")


def test_image_path_that_is_a_folder(scene_dir):
    (scene_dir / "view.color.png").unlink()
    (scene_dir / "view.color.png").mkdir()
    with pytest.raises(SceneError, match="is a folder"):
        load_scene(scene_dir)
