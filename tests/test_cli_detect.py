"""`untwine detect` end to end: outputs, and bad input as one line with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import REAL_HEIGHT_RANGE, REAL_PIXEL_SIZE, real_images
from untwine.cli import main
from untwine.vision.synthetic import random_scene


@pytest.fixture
def scene_png(tmp_path: Path) -> Path:
    frame, _ = random_scene(2, n_parts=8, size=(200, 200), pixel_size=0.0005)
    grey = np.clip(frame.data / 0.05 * 255, 0, 255).astype(np.uint8)
    path = tmp_path / "scene.png"
    Image.fromarray(grey).save(path)
    return path


@pytest.mark.parametrize("method", ["fge", "emap"])
def test_detect_writes_json_and_overlay(tmp_path: Path, scene_png: Path, method: str) -> None:
    out, pic = tmp_path / "g.json", tmp_path / "o.png"
    rc = main(
        [
            "detect",
            str(scene_png),
            "--method",
            method,
            "--pixel-size",
            "0.0005",
            "--height-range",
            "0.05",
            "--top",
            "3",
            "--json",
            str(out),
            "--overlay",
            str(pic),
        ]
    )
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["method"] == method and 1 <= len(doc["grasps"]) <= 3
    assert set(doc["grasps"][0]) >= {"u", "v", "yaw", "width", "height", "score"}
    assert "total" in doc["timing_ms"]
    img = np.asarray(Image.open(pic))
    assert img.ndim == 3 and img.shape[1] >= 200 * (2 if method == "emap" else 1)


def test_npz_with_intrinsics(tmp_path: Path) -> None:
    depth = np.full((120, 160), 0.6, np.float32)
    depth[40:80, 60:66] = 0.594  # a 6 mm bar on the floor
    K = np.array([[500.0, 0, 80], [0, 500.0, 60], [0, 0, 1]])
    np.savez(tmp_path / "d.npz", depth=depth, K=K)
    assert main(["detect", str(tmp_path / "d.npz"), "--json", str(tmp_path / "g.json")]) == 0
    assert json.loads((tmp_path / "g.json").read_text())["grasps"]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "untwine.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_bad_inputs_one_line_exit_2(tmp_path: Path, scene_png: Path) -> None:
    (tmp_path / "junk.png").write_text("not an image")
    (tmp_path / "empty.npy").write_bytes(b"")
    cases = [
        ["detect", str(tmp_path / "missing.png"), "--pixel-size", "0.001", "--height-range", "1"],
        ["detect", str(tmp_path / "junk.png"), "--pixel-size", "0.001", "--height-range", "1"],
        ["detect", str(tmp_path / "empty.npy"), "--pixel-size", "0.001"],
        ["detect", str(scene_png)],
        ["detect", str(scene_png), "--pixel-size", "0", "--height-range", "0.05"],
        ["detect", str(scene_png), "--pixel-size", "0.0005", "--height-range", "-1"],
        [
            "detect",
            str(scene_png),
            "--pixel-size",
            "0.0005",
            "--height-range",
            "0.05",
            "--top",
            "0",
        ],
        ["detect", str(scene_png), "--intrinsics", "1,2,3"],
        [
            "detect",
            str(scene_png),
            "--pixel-size",
            "0.0005",
            "--height-range",
            "0.05",
            "--overlay",
            "/proc/forbidden/o.png",
        ],
    ]
    for args in cases:
        r = _run(*args)
        assert r.returncode == 2, (args, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("untwine: error:"), (args, r.stderr)
        assert "Traceback" not in r.stderr


def test_real_image_detect(tmp_path: Path) -> None:
    images = real_images()
    if not images:
        pytest.skip("../shared/real-depth is not present")
    rc = main(
        [
            "detect",
            str(images[0]),
            "--method",
            "emap",
            "--pixel-size",
            str(REAL_PIXEL_SIZE),
            "--height-range",
            str(REAL_HEIGHT_RANGE),
            "--overlay",
            str(tmp_path / "o.png"),
        ]
    )
    assert rc == 0 and (tmp_path / "o.png").exists()


def _bar_png(path: Path) -> Path:
    """A 200x200 image with one bar, rows 95-104 by columns 40-159, at half the grey range."""
    grey = np.zeros((200, 200), np.uint8)
    grey[95:105, 40:160] = 128
    Image.fromarray(grey).save(path)
    return path


@pytest.mark.parametrize(("pixel_size", "height_range"), [(0.0005, 0.05), (0.001, 0.1)])
def test_detect_scales_by_pixel_size_and_height_range(
    tmp_path: Path, pixel_size: float, height_range: float
) -> None:
    """The grasp lies on the bar and closes across it; its opening follows the bar's width
    in metres (``--pixel-size``) and its fingertip height the bar's height
    (``--height-range``): no deeper than the gripper's insertion depth under its top."""
    from untwine.vision.fge import FGEConfig
    from untwine.vision.grasp import GripperModel

    out = tmp_path / "g.json"
    args = ["detect", str(_bar_png(tmp_path / "bar.png")), "--json", str(out)]
    args += ["--pixel-size", str(pixel_size), "--height-range", str(height_range)]
    assert main(args) == 0
    g = json.loads(out.read_text())["grasps"][0]
    assert 95 <= g["v"] <= 104 and 40 <= g["u"] <= 159
    assert abs(np.cos(g["yaw"])) <= np.sin(np.pi / 8) + 1e-9  # closing across the bar (world y)
    top = height_range * 128 / 255
    gripper, cfg = GripperModel(), FGEConfig()
    assert top - gripper.insertion_depth - 1e-6 <= g["height"] <= top - cfg.min_contact + 1e-6
    work = max(pixel_size, cfg.work_pixel_size or 0.0)  # FGE works at 1 mm or coarser
    material = 10 * pixel_size
    expected = material + 2 * cfg.width_margin + work
    assert abs(g["width"] - expected) <= 2 * work, (g["width"], expected)
