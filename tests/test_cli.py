"""`graspd preprocess` as a user runs it: a real process, its output and exit status."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import open3d as o3d

from service.core.scene import write_scene
from service.perception.preprocess_report import PreprocessReport


def graspd(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "service.cli.graspd", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[1],
    )


def test_preprocess_json_on_the_bundled_sample(tmp_path):
    out = tmp_path / "cloud.ply"
    run = graspd("preprocess", "--json", "--out", str(out))
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    for key in ("T_world_bin", "fit_quality", "bin_size_m", "num_points", "timings_ms"):
        assert key in result
    assert PreprocessReport.model_validate(result).localized
    assert np.array(result["T_world_bin"]).shape == (4, 4)
    np.testing.assert_allclose(result["bin_size_m"], [0.6, 0.4, 0.23])
    cloud = o3d.io.read_point_cloud(str(out))
    assert len(cloud.points) == result["num_points"]["outliers"]
    assert cloud.has_normals() and cloud.has_colors()


def test_overlay_draws_the_fitted_bin(tmp_path):
    out = tmp_path / "fit.png"
    run = graspd("preprocess", "--overlay", str(out))
    assert run.returncode == 0, run.stderr
    from PIL import Image

    from service.core.scene import sample_scene_dir

    drawn = np.asarray(Image.open(out))
    original = np.asarray(Image.open(sample_scene_dir() / "view.color.png"))
    assert drawn.shape == original.shape
    changed = np.any(drawn != original, axis=2)
    assert 0.002 < changed.mean() < 0.1  # lines, not a repaint
    assert (np.abs(drawn[changed].astype(int) - [40, 230, 60]).sum(axis=1) < 30).sum() > 200


def test_preprocess_text_output():
    run = graspd("preprocess")
    assert run.returncode == 0, run.stderr
    for text in (
        "bin fit    quality",
        "bin size   0.600 x 0.400 x 0.230 m",
        "T_world_bin",
        "ms         points",
    ):
        assert text in run.stdout


def test_malformed_scene_exits_2_with_the_reason(tmp_path):
    (tmp_path / "scene.json").write_text('{"format": "scene/v1", "views": []}')
    run = graspd("preprocess", str(tmp_path))
    assert run.returncode == 2
    assert "views" in run.stderr and "Traceback" not in run.stderr


def test_no_bin_exits_3(tmp_path, rendered):
    write_scene(tmp_path, rendered(2, with_bin=False).scene)
    run = graspd("preprocess", str(tmp_path))
    assert run.returncode == 3
    assert "bin not found" in run.stderr and "Traceback" not in run.stderr


def test_help_explains():
    run = graspd("preprocess", "--help")
    assert run.returncode == 0
    assert "bundled sample" in run.stdout and "Exit status" in run.stdout


def test_options_from_the_environment_and_their_errors(monkeypatch):
    monkeypatch.setenv("GRASPD_NUM_POINTS", "100")
    run = graspd("preprocess", "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["sampled_points"] == 100
    assert (
        json.loads(graspd("preprocess", "--json", "--num-points", "50").stdout)["sampled_points"]
        == 50
    )
    monkeypatch.setenv("GRASPD_NUM_POINTS", "many")
    run = graspd("preprocess")
    assert (
        run.returncode == 2
        and "GRASPD_NUM_POINTS='many': Input should be a valid integer" in run.stderr
    )
    monkeypatch.delenv("GRASPD_NUM_POINTS")
    run = graspd("preprocess", "--min-confidence", "2")
    assert run.returncode == 2 and "invalid option" in run.stderr and "Traceback" not in run.stderr
