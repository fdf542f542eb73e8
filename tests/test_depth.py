"""Depth frames, intrinsics bookkeeping and loaders."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from untwine.errors import UntwineError
from untwine.vision.depth import CameraIntrinsics, DepthFrame
from untwine.vision.io import load_depth


def _pinhole(w: int = 64, h: int = 48) -> DepthFrame:
    k = CameraIntrinsics(50.0, 52.0, w / 2 + 1.5, h / 2 - 2.0, w, h)
    rng = np.random.default_rng(0)
    return DepthFrame(0.6 + 0.01 * rng.random((h, w)).astype(np.float32), intrinsics=k)


def test_resize_keeps_rays() -> None:
    f = _pinhole()
    g = f.resize(128, 96)
    # the centre of pixel (10, 7) in f covers the centres of pixels (20.5, 14.5) in g
    p = f.deproject(np.array(10.0), np.array(7.0), np.array(1.0))
    q = g.deproject(np.array(20.5), np.array(14.5), np.array(1.0))
    np.testing.assert_allclose(p, q, atol=1e-9)


def test_crop_keeps_rays() -> None:
    f = _pinhole()
    g = f.crop(5, 3, 40, 30)
    p = f.deproject(np.array(12.0), np.array(9.0), np.array(1.0))
    q = g.deproject(np.array(7.0), np.array(6.0), np.array(1.0))
    np.testing.assert_allclose(p, q, atol=1e-12)
    assert g.data[6, 7] == f.data[9, 12]


def test_height_map_crop_and_resize_keep_world_positions() -> None:
    f = DepthFrame(np.zeros((40, 60), np.float32), pixel_size=0.001, origin=(0.1, 0.2))
    c = f.crop(10, 5, 20, 20)
    np.testing.assert_allclose(
        c.to_world(np.array(0.0), np.array(0.0))[:2], f.to_world(np.array(10.0), np.array(5.0))[:2]
    )
    r = f.resize(30, 20)
    assert r.pixel_size == pytest.approx(0.002)
    # pixel (0, 0) of r covers pixels (0..1, 0..1) of f: its centre is their mean
    np.testing.assert_allclose(
        r.to_world(np.array(0.0), np.array(0.0))[:2], f.to_world(np.array(0.5), np.array(0.5))[:2]
    )


def test_pinhole_to_height_map_and_back_to_world() -> None:
    w = h = 32
    k = CameraIntrinsics.from_fov(np.deg2rad(45), w, h)
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    pose[:3, 3] = [0.0, 0.0, 0.5]
    depth = np.full((h, w), 0.5, np.float32)
    depth[10:14, 20:24] = 0.45  # a 5 cm block
    f = DepthFrame(depth, intrinsics=k, pose=pose)
    hm = f.height_map(floor_depth=0.5)
    assert hm.data[12, 22] == pytest.approx(0.05)
    world = hm.grasp_to_world(22.0, 12.0, 0.05)
    direct = f.to_world(np.array(22.0), np.array(12.0))
    np.testing.assert_allclose(world, direct, atol=1e-6)
    assert world[2] == pytest.approx(0.05)


def test_intrinsics_must_match_image() -> None:
    k = CameraIntrinsics(50, 50, 32, 24, 64, 48)
    with pytest.raises(UntwineError, match="intrinsics"):
        DepthFrame(np.zeros((10, 10), np.float32), intrinsics=k)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), 5.0])
def test_bad_pixel_size(bad: float) -> None:
    with pytest.raises(UntwineError):
        DepthFrame(np.zeros((4, 4), np.float32), pixel_size=bad)


def test_too_large_refused() -> None:
    with pytest.raises(UntwineError, match="8192"):
        DepthFrame(np.zeros((2, 8193), np.float32), pixel_size=0.001)


def test_loaders_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(1)
    depth = (0.5 + 0.1 * rng.random((20, 30))).astype(np.float32)
    K = np.array([[40.0, 0, 15], [0, 40.0, 10], [0, 0, 1]])
    np.savez(tmp_path / "a.npz", depth=depth, K=K)
    f = load_depth(tmp_path / "a.npz")
    assert f.intrinsics is not None and f.intrinsics.fx == 40.0
    np.testing.assert_allclose(f.data, depth)

    mm = (depth * 1000).astype(np.uint16)
    Image.fromarray(mm).save(tmp_path / "d.png")
    g = load_depth(tmp_path / "d.png", intrinsics=CameraIntrinsics.from_matrix(K, 30, 20))
    np.testing.assert_allclose(g.data, mm / 1000.0, atol=1e-6)

    grey = (rng.random((20, 30)) * 255).astype(np.uint8)
    Image.fromarray(np.repeat(grey[..., None], 3, axis=2)).save(tmp_path / "h.png")
    h = load_depth(tmp_path / "h.png", pixel_size=0.0005, height_range=0.13)
    assert h.is_height_map and h.pixel_size == 0.0005
    np.testing.assert_allclose(h.data, grey * (0.13 / 255), rtol=1e-6)

    np.save(tmp_path / "h.npy", grey.astype(np.float32) / 1000)
    n = load_depth(tmp_path / "h.npy", pixel_size=0.001)
    assert n.is_height_map


def test_load_depth_bad_inputs(tmp_path) -> None:
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "text.png").write_text("hello, not an image")
    good = tmp_path / "good.png"
    Image.fromarray((np.arange(400).reshape(20, 20) % 255).astype(np.uint8)).save(good)
    (tmp_path / "trunc.png").write_bytes(good.read_bytes()[:60])
    Image.fromarray(np.zeros((8, 8), np.uint8)).save(tmp_path / "const.png")
    Image.fromarray(np.zeros((4, 8193), np.uint8)).save(tmp_path / "huge.png")
    np.save(tmp_path / "s.npy", np.array([["a", "b"]]))
    np.save(tmp_path / "nan.npy", np.full((5, 5), np.nan, np.float32))
    np.save(tmp_path / "mm.npy", np.full((5, 5), 500.0, np.float32) + np.eye(5, dtype=np.float32))
    cases = {
        "missing.png": "no such file",
        "empty.png": "empty",
        "text.png": "not a readable image",
        "trunc.png": "not a readable image",
        "const.png": "constant",
        "huge.png": "8192",
        "s.npy": "numeric",
        "nan.npy": "no valid",
        "mm.npy": "not in metres",
    }
    for name, message in cases.items():
        with pytest.raises(UntwineError, match=message):
            load_depth(tmp_path / name, pixel_size=0.001, height_range=0.1)
    with pytest.raises(UntwineError, match="pixel size"):
        load_depth(good, pixel_size=-1.0, height_range=0.1)
    with pytest.raises(UntwineError, match="needs --pixel-size"):
        load_depth(good)


def test_vision_runs_without_the_simulator() -> None:
    """untwine.vision must run on a robot PC without MuJoCo or torch."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import untwine.vision.commands, untwine.vision.emap, untwine.vision.fge\n"
        "bad = [m for m in ('mujoco', 'torch', 'untwine.sim', 'untwine.bench') "
        "if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
