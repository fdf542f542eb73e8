"""`untwine demo` and `untwine bench perception` end to end, on small inputs."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from untwine.bench.perception import bench_perception
from untwine.cli import main
from untwine.vision.fge import detect_grasps
from untwine.vision.io import load_depth


def test_demo_runs_fge_against_pdp_and_pdp_r_on_the_empty_task(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    assert (
        main(["demo", "--out", str(out), "--episodes", "1", "--parts", "1", "--workers", "1"]) == 0
    )
    doc = json.loads((out / "bench.json").read_text())
    assert doc["complete"] and doc["config"]["task"] == "empty"
    rows = {(r["policy"], r["shape"]): r for r in doc["results"]}
    assert set(rows) == {(p, s) for p in ("fge", "pdp", "pdp_r") for s in ("u_bolt", "coil")}
    for (policy, shape), r in rows.items():
        assert r["episodes"] == 1 and r["parts_at_start"] == 1, (policy, shape)
        mine = [a for a in doc["attempts"] if (a["policy"], a["shape"]) == (policy, shape)]
        assert r["attempts"] == len(mine) >= 1
        assert r["successes"] == sum(a["kind"] == "pick" and a["n_transported"] == 1 for a in mine)
    readme = (out / "report" / "README.md").read_text()
    assert "### empty: Success rate (%) - ours (thesis)" in readme
    assert "goal attempts are picks and pulls" in readme
    assert "| fge |" in readme and "| pdp |" in readme and "| pdp_r |" in readme
    assert (out / "report" / "empty.png").exists()


def _images(folder: Path) -> Path:
    folder.mkdir()
    grey = np.zeros((120, 160), np.uint8)
    grey[50:60, 30:130] = 128  # one bar
    Image.fromarray(grey).save(folder / "bar.png")
    wide = np.zeros((10, 1200), np.uint8)
    wide[4:6, 100:200] = 60
    Image.fromarray(wide).save(folder / "full-frame.png")  # over max_side: skipped
    return folder


def test_bench_perception_times_fge_and_emap_on_each_image(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _images(tmp_path / "imgs")
    threads = cv2.getNumThreads()
    rows = bench_perception(folder, pixel_size=0.001, height_range=0.05, repeats=2)
    assert cv2.getNumThreads() == threads  # one core while timing, then as before
    (row,) = rows  # the 1200 px frame is over max_side
    frame = load_depth(folder / "bar.png", pixel_size=0.001, height_range=0.05)
    assert (row.image, row.width, row.height) == ("bar.png", 160, 120)
    assert row.n_grasps == len(detect_grasps(frame)) > 0
    assert row.fge_ms > 0 and row.emap_ms > 0
    args = ["bench", "perception", "--images", str(folder), "--pixel-size", "0.001"]
    assert main([*args, "--height-range", "0.05", "--repeats", "1"]) == 0
    text = capsys.readouterr().out
    assert "bar.png" in text and "160x120" in text and "full-frame" not in text
    assert main(["bench", "perception", "--images", str(tmp_path / "none")]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["bench", "perception", "--images", str(tmp_path / "empty")]) == 2
    assert "no .png or .npz" in capsys.readouterr().err


@pytest.mark.slow
def test_the_default_demo_shows_a_drop_and_a_pull(tmp_path: Path) -> None:
    """`make demo` as a newcomer runs it: fge against pdp, and the report pictures a drop
    and a pull (the chapter-3 actions the comparison is about). About 40 s on 2 cores."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    readme = (out / "report" / "README.md").read_text()
    for kind in ("drop", "pull"):
        shown = [
            s for s in ("u_bolt", "coil") if f"(pictures/pdp-empty-{s}-0-{kind}.png)" in readme
        ]
        assert shown, f"the report shows no {kind}"
        assert (out / "report" / "pictures" / f"pdp-empty-{shown[0]}-0-{kind}.png").is_file()
