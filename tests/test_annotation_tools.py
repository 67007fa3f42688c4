"""Readers of the two annotation tools' files, on files written the way those tools write them."""

import json

import numpy as np
import pytest
from PIL import Image

from training.data.annotation_tools import (
    BAD,
    GOOD,
    NEUTRAL,
    AnnotationError,
    PixelLine,
    read_pat_mask,
    read_via_lines,
    via_export,
    write_pat,
)


def pat_config(labels):
    """A Pixel Annotation Tool config.json with (name, id, colour) labels."""
    return {
        "labels": {
            name: {"categorie": "c", "color": list(color), "id": i, "id_categorie": 0, "name": name}
            for name, i, color in labels
        }
    }


def test_pat_mask_with_the_tools_own_config(tmp_path):
    ids = np.zeros((4, 6), dtype=np.uint8)
    ids[1, 1:3], ids[2, 4], ids[3, 0] = 7, 3, 5
    Image.fromarray(ids).save(tmp_path / "img_mask.png")
    config = pat_config(
        [
            ("unlabeled", 0, (0, 0, 0)),
            ("Good", 7, (0, 255, 0)),
            ("bad", 3, (255, 0, 0)),
            ("bin", 5, (0, 0, 255)),
        ]
    )
    (tmp_path / "config.json").write_text(json.dumps(config))
    classes = read_pat_mask(tmp_path / "img_mask.png", tmp_path / "config.json")
    expected = np.full((4, 6), NEUTRAL)
    expected[1, 1:3], expected[2, 4] = GOOD, BAD
    np.testing.assert_array_equal(classes, expected)  # "bin" and "unlabeled" are neutral


def test_pat_mask_saved_as_rgb_grey_reads_the_same(tmp_path):
    ids = np.array([[0, 1], [2, 1]], dtype=np.uint8)
    Image.fromarray(np.repeat(ids[:, :, None], 3, axis=2)).save(tmp_path / "a_mask.png")
    np.testing.assert_array_equal(read_pat_mask(tmp_path / "a_mask.png"), ids)


def test_pat_round_trip(tmp_path):
    mask = np.random.default_rng(0).integers(0, 3, (30, 40)).astype(np.uint8)
    files = write_pat(mask, tmp_path, "view.color.png")
    assert files["mask"] == "view.color_mask.png"
    assert (tmp_path / "view.color_color_mask.png").exists()
    np.testing.assert_array_equal(
        read_pat_mask(tmp_path / files["mask"], tmp_path / "config.json"), mask
    )


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("colour", "looks like a *_color_mask.png"),
        ("unknown-id", "pixel values [9]"),
        ("no-good", "needs labels named 'good' and 'bad'"),
        ("not-json", "not valid JSON"),
        ("missing", "no such mask file"),
    ],
)
def test_pat_errors_say_what_is_wrong(tmp_path, setup, message):
    mask = tmp_path / "m_mask.png"
    config = tmp_path / "config.json"
    Image.fromarray(np.array([[0, 1], [2, 9 if setup == "unknown-id" else 1]], np.uint8)).save(mask)
    config.write_text(
        json.dumps(
            pat_config([("good", 1, (0, 255, 0)), ("bad", 2, (255, 0, 0)), ("x", 0, (0, 0, 0))])
        )
    )
    if setup == "colour":
        Image.fromarray(np.array([[[0, 255, 0], [255, 0, 0]]], np.uint8)).save(mask)
    elif setup == "no-good":
        config.write_text(json.dumps(pat_config([("ok", 1, (0, 255, 0))])))
    elif setup == "not-json":
        config.write_text("{labels:")
    elif setup == "missing":
        mask = tmp_path / "nothing_mask.png"
    with pytest.raises(AnnotationError, match=message.replace("[", r"\[").replace("*", r"\*")):
        read_pat_mask(mask, config)


def via_region(xs, ys, value, shape="polyline"):
    return {
        "shape_attributes": {"name": shape, "all_points_x": xs, "all_points_y": ys},
        "region_attributes": {"grasp": value},
    }


def test_via2_export_lines(tmp_path):
    export = {
        "other.png123": {
            "filename": "other.png",
            "size": 123,
            "regions": [],
            "file_attributes": {},
        },
        "heightmap.png4567": {
            "filename": "heightmap.png",
            "size": 4567,
            "regions": [
                via_region([10, 14], [20, 20], "good"),
                via_region([30, 31, 30], [5, 8, 12], "Bad"),  # first and last points count
            ],
            "file_attributes": {},
        },
    }
    path = tmp_path / "via.json"
    path.write_text(json.dumps(export))
    lines = read_via_lines(path, "heightmap.png")
    assert lines == [PixelLine(10, 20, 14, 20, GOOD), PixelLine(30, 5, 30, 12, BAD)]


def test_via_project_file_and_via1_regions_and_checkbox_attributes(tmp_path):
    project = {
        "_via_settings": {},
        "_via_img_metadata": {
            "hm.png99": {
                "filename": "hm.png",
                "size": 99,
                "regions": {"0": via_region([1, 2], [3, 4], {"good": True, "bad": False})},
                "file_attributes": {},
            }
        },
        "_via_attributes": {"region": {"grasp": {"type": "checkbox"}}},
    }
    path = tmp_path / "project.json"
    path.write_text(json.dumps(project))
    assert read_via_lines(path, "hm.png") == [PixelLine(1, 3, 2, 4, GOOD)]


@pytest.mark.parametrize(
    ("region", "image", "message"),
    [
        (via_region([1, 5], [1, 1], "good", shape="rect"), "h.png", "shape 'rect'"),
        (via_region([1], [1], "good"), "h.png", "at least two points"),
        (via_region([1, 5], [1, 1], "maybe"), "h.png", "expected 'good' or 'bad'"),
        (via_region([1, 1], [2, 2], "good"), "h.png", "no length"),
        (via_region([1, 5], [1, 1], "good"), "elsewhere.png", "no annotations of 'elsewhere.png'"),
    ],
)
def test_via_errors_name_the_region(tmp_path, region, image, message):
    path = tmp_path / "via.json"
    path.write_text(json.dumps({"h.png1": {"filename": "h.png", "size": 1, "regions": [region]}}))
    with pytest.raises(AnnotationError, match=message):
        read_via_lines(path, image)


def test_via_export_reads_back(tmp_path):
    lines = [PixelLine(1.5, 2.25, 3.0, 4.0, GOOD), PixelLine(9, 9, 12, 5, BAD)]
    path = tmp_path / "v.json"
    path.write_text(json.dumps(via_export(lines, "hm.png", 321)))
    assert read_via_lines(path, "hm.png") == lines
