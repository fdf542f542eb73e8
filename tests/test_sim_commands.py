"""``untwine sim`` / ``untwine view`` from the command line (headless)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from untwine.cli import main


def test_sim_command_writes_pictures_and_json(tmp_path) -> None:
    out = tmp_path / "o.json"
    depth = tmp_path / "d.png"
    rgb = tmp_path / "rgb.png"
    rc = main(
        [
            "sim",
            "--parts",
            "u_bolt:3",
            "--parts",
            "c_ring:2",
            "--seed",
            "2",
            "--pick",
            "--depth",
            str(depth),
            "--rgb",
            str(rgb),
            "--json",
            str(out),
        ]
    )
    assert rc == 0
    doc = json.loads(out.read_text())
    assert len(doc["parts"]) == 5 and {"shape", "pose"} <= set(doc["parts"][0])
    outcome = doc["outcome"]
    assert outcome["valid"] and outcome["action"]["kind"] == "pick"
    # the failure mode is the one its transported parts give (thesis: A none, B several)
    n = len(outcome["transported"])
    assert outcome["failure"] == ("A" if n == 0 else None if n == 1 else "B")
    assert set(outcome["transported"]) <= set(outcome["moved"]) <= set(range(5))
    assert all(outcome["destinations"][str(i)] == "goal" for i in outcome["transported"])
    assert "settle_s" in doc["timing_s"]
    img = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)
    assert img.dtype.name == "uint16" and img.shape == (512, 512) and img.max() > 500
    assert rgb.stat().st_size > 1000


def test_bad_input_and_no_display_exit_2(monkeypatch, capsys) -> None:
    assert main(["sim", "--parts", "nope:3"]) == 2
    assert "known: u_bolt" in capsys.readouterr().err
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", "--parts", "u_bolt:2"]) == 2
    assert "display" in capsys.readouterr().err


def test_video_is_a_real_mp4(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as imageio
    import numpy as np

    from untwine.scene.commands import _save_video

    frames = [np.full((36, 48, 3), 40 * k, np.uint8) for k in range(5)]
    out = tmp_path / "pick.mp4"
    _save_video(frames, str(out))
    reader = imageio.get_reader(str(out))
    assert reader.count_frames() == 5 and reader.get_data(0).shape == (36, 48, 3)
    assert not (tmp_path / "pick").exists()  # no PNG fallback


def test_a_colour_picture_leaves_the_depth_camera_right() -> None:
    """Regression: a second renderer (the colour picture) left its GL context current and
    the depth camera's next frames were garbage (FGE then found nothing to grasp)."""
    from untwine.scene.commands import _rgb
    from untwine.sim import SimCell

    cell = SimCell()
    cell.reset(["u_bolt:3", "c_ring:2"], seed=2)
    before = cell.observe_full("main")
    assert _rgb(cell).shape[-1] == 3
    after = cell.observe_full("main")
    assert np.array_equal(before.frame.data, after.frame.data, equal_nan=True)
    assert np.array_equal(before.mask, after.mask)
    cell.close()


def test_rgb_picture_does_not_blind_the_pick(tmp_path) -> None:
    out = tmp_path / "o.json"
    args = ["sim", "--parts", "u_bolt:3", "--parts", "c_ring:2", "--seed", "2", "--pick"]
    assert main([*args, "--rgb", str(tmp_path / "rgb.png"), "--json", str(out)]) == 0
    outcome = json.loads(out.read_text())["outcome"]
    assert outcome["action"]["z"] < 0.1 and outcome["duration_s"] > 0
