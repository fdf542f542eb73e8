"""Hostile input, table-driven: every case runs the real ``untwine`` command in a subprocess.

Each case gets a fresh folder with the same small files (images, arrays, part
files, logs, a FIFO made with ``os.mkfifo``) as its working directory, runs one
command line that must be refused, and asserts: exit status 2, exactly one
line on stderr, no traceback, the line says what is wrong, and nothing in the
folder was created, changed or removed. The commands run a few at a time, all
before the first assertion, so the module takes seconds, not minutes.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

SRC = Path(__file__).resolve().parents[1] / "src"
HM = ["--pixel-size", "0.0005", "--height-range", "0.13"]


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    says: str
    """A piece of the one stderr line (case-insensitive)."""


def _png_header(width: int, height: int) -> bytes:
    """A PNG that declares ``width x height`` pixels and holds none (a bomb, cheaply)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b""))
        + chunk(b"IEND", b"")
    )


def _bench_log() -> dict:
    """A benchmark log as `untwine bench` writes it (one planned episode, none finished)."""
    spec = {
        "policy": "fge",
        "task": "empty",
        "shape": "u_bolt",
        "episode": 0,
        "seed": 1,
        "n_parts": 3,
        "attempts": 2,
        "lift": "gripper",
        "pictures": None,
    }
    config = {"task": "empty", "policies": ["fge"], "shapes": ["u_bolt"], "episodes": [spec]}
    return {"results": [], "attempts": [], "episodes": [], "config": config, "complete": False}


def make_assets(d: Path) -> None:
    """The files every case finds in its folder."""
    rng = np.random.default_rng(0)
    height = rng.random((60, 80)).astype(np.float32) * 0.05
    Image.fromarray((height / 0.13 * 255).astype(np.uint8)).save(d / "h8.png")
    Image.fromarray(rng.integers(0, 255, (20, 20, 3), np.uint8)).save(d / "colour.png")
    Image.fromarray(np.full((20, 20), 900, np.uint16)).save(d / "flat16.png")
    (d / "empty.png").write_bytes(b"")
    (d / "text.png").write_text("not an image\n")
    (d / "cut.png").write_bytes((d / "h8.png").read_bytes()[:60])
    (d / "bomb.png").write_bytes(_png_header(20000, 20000))
    (d / "big.png").write_bytes(_png_header(9000, 9000))
    (d / "adir").mkdir()
    os.mkfifo(d / "fifo")
    np.save(d / "line.npy", np.zeros(50, np.float32))
    np.save(d / "cube.npy", np.zeros((4, 5, 6), np.float32))
    np.save(d / "words.npy", np.array([["a", "b"], ["c", "d"]]))
    np.save(d / "nan.npy", np.full((30, 30), np.nan, np.float32))
    np.save(d / "mm.npy", height * 1e6)
    np.savez(d / "ps_text.npz", height=height, pixel_size=np.array("0.0005"))
    np.savez(d / "ps_empty.npz", height=height, pixel_size=np.array([], np.float32))
    np.savez(d / "ps_nan.npz", height=height, pixel_size=np.float32("nan"))
    np.savez(d / "ps_tiny.npz", height=height, pixel_size=np.float64(1e-12))
    np.savez(d / "ps_neg.npz", height=height, pixel_size=np.float32(-0.001))
    np.savez(d / "keys.npz", heights=height)
    np.savez(d / "hm.npz", height=height, pixel_size=np.float32(0.0005))
    (d / "bad.npz").write_bytes(b"PK\x03\x04" + bytes(100))
    (d / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (d / "part_flat.json").write_text(json.dumps({"skeleton": [[0, 0, 0]] * 5, "radius": 0.003}))
    (d / "part_nan.json").write_text('{"skeleton": [[0, 0, 0], [NaN, 0, 0]], "radius": 0.003}')
    (d / "part_text.json").write_text(json.dumps({"skeleton": "u", "radius": "thick"}))
    (d / "foreign.json").write_text(json.dumps({"someone": "else's file"}))
    (d / "binary.json").write_bytes(bytes(range(256)))
    (d / "afile").write_text("a file, not a folder\n")
    log = _bench_log()
    (d / "log.json").write_text(json.dumps(log))
    broken = json.loads(json.dumps(log))
    broken["episodes"] = [{"key": "fge|empty|u_bolt|0", "spec": log["config"]["episodes"][0]}]
    (d / "edited.json").write_text(json.dumps(broken))
    stranger = json.loads(json.dumps(log))
    stranger["episodes"] = [{"key": "nobody|knows", "valid": True}]
    (d / "stranger.json").write_text(json.dumps(stranger))
    # dataset folders: a damaged one, one with a binary manifest, one with a foreign one,
    # one whose manifest has the right format and a wrong structure, shards without one
    for name, manifest in (
        ("ds_binary", bytes(range(256))),
        ("ds_foreign", json.dumps({"format": "other", "config": {}}).encode()),
        ("ds_malformed", json.dumps({"format": "untwine-dataset", "config": [1]}).encode()),
        ("ds_deep", b"[" * 100_000 + b"]" * 100_000),
    ):
        (d / name).mkdir()
        (d / name / "manifest.json").write_bytes(manifest)
    (d / "ds_damaged").mkdir()
    (d / "ds_damaged" / "u_bolt-00000.npz").write_bytes(b"PK\x03\x04" + bytes(300))
    (d / "ds_damaged" / "manifest.json").write_text(
        json.dumps({"format": "untwine-dataset", "config": {"specs": []}, "episodes": []})
    )
    (d / "shards_only").mkdir()
    (d / "shards_only" / "u_bolt-00000.npz").write_bytes(b"PK\x03\x04" + bytes(300))
    (d / "run").mkdir()
    (d / "run" / "last.safetensors").write_bytes(b"")


CASES: tuple[Case, ...] = (
    # ---------------------------------------------------------------- detect
    Case("detect-missing", ("detect", "nope.png", *HM), "no such file"),
    Case("detect-empty", ("detect", "empty.png", *HM), "empty"),
    Case("detect-not-image", ("detect", "text.png", *HM), "not a readable image"),
    Case("detect-truncated", ("detect", "cut.png", *HM), "not a readable image"),
    Case("detect-directory", ("detect", "adir", *HM), "directory"),
    Case("detect-fifo-input", ("detect", "fifo", *HM), "not a regular file"),
    Case("detect-bomb", ("detect", "bomb.png", *HM), "limit"),
    Case("detect-big", ("detect", "big.png", *HM), "limit"),
    Case("detect-colour", ("detect", "colour.png", *HM), "colour"),
    Case("detect-no-scale", ("detect", "h8.png"), "pixel-size"),
    Case(
        "detect-ps-zero",
        ("detect", "h8.png", "--pixel-size", "0", "--height-range", "0.1"),
        "positive",
    ),
    Case(
        "detect-ps-nan",
        ("detect", "h8.png", "--pixel-size", "nan", "--height-range", "0.1"),
        "positive",
    ),
    Case(
        "detect-ps-inf",
        ("detect", "h8.png", "--pixel-size", "inf", "--height-range", "0.1"),
        "positive",
    ),
    Case(
        "detect-ps-huge",
        ("detect", "h8.png", "--pixel-size", "1e9", "--height-range", "0.1"),
        "absurd",
    ),
    Case(
        "detect-ps-1e-5",
        ("detect", "h8.png", "--pixel-size", "1e-5", "--height-range", "0.1"),
        "too fine",
    ),
    Case(
        "detect-ps-1e-8",
        ("detect", "h8.png", "--pixel-size", "1e-8", "--height-range", "0.1"),
        "too fine",
    ),
    Case(
        "detect-ps-1e-12",
        ("detect", "h8.png", "--pixel-size", "1e-12", "--height-range", "0.1"),
        "too fine",
    ),
    Case(
        "detect-range-huge",
        ("detect", "h8.png", "--pixel-size", "5e-4", "--height-range", "1e9"),
        "absurd",
    ),
    Case(
        "detect-range-nan",
        ("detect", "h8.png", "--pixel-size", "5e-4", "--height-range", "nan"),
        "positive",
    ),
    Case("detect-top-zero", ("detect", "h8.png", *HM, "--top", "0"), "--top"),
    Case("detect-overlay-fifo", ("detect", "h8.png", *HM, "--overlay", "fifo"), "fifo"),
    Case("detect-overlay-dir", ("detect", "h8.png", *HM, "--overlay", "adir"), "directory"),
    Case(
        "detect-json-under-file",
        ("detect", "h8.png", *HM, "--json", "afile/x.json"),
        "not a directory",
    ),
    Case("detect-json-fifo", ("detect", "h8.png", *HM, "--json", "fifo"), "fifo"),
    Case("detect-npy-line", ("detect", "line.npy", "--pixel-size", "5e-4"), "2-d"),
    Case("detect-npy-cube", ("detect", "cube.npy", "--pixel-size", "5e-4"), "2-d"),
    Case("detect-npy-words", ("detect", "words.npy", "--pixel-size", "5e-4"), "numeric"),
    Case("detect-npy-nan", ("detect", "nan.npy", "--pixel-size", "5e-4"), "valid"),
    Case("detect-npy-mm", ("detect", "mm.npy", "--pixel-size", "5e-4"), "metres"),
    Case("detect-npz-ps-text", ("detect", "ps_text.npz"), "one number"),
    Case("detect-npz-ps-empty", ("detect", "ps_empty.npz"), "one number"),
    Case("detect-npz-ps-nan", ("detect", "ps_nan.npz"), "positive"),
    Case("detect-npz-ps-neg", ("detect", "ps_neg.npz"), "positive"),
    Case("detect-npz-ps-tiny", ("detect", "ps_tiny.npz"), "too fine"),
    Case("detect-npz-keys", ("detect", "keys.npz"), "needs a 'depth'"),
    Case("detect-npz-damaged", ("detect", "bad.npz"), "not a readable .npz"),
    Case("detect-16bit-flat", ("detect", "flat16.png", "--pixel-size", "5e-4"), "constant"),
    Case("intr-npz", ("detect", "hm.npz", "--intrinsics", "500,500,40,30"), "depth"),
    Case("intr-empty", ("detect", "empty.png", "--intrinsics", "500,500,40,30"), "empty"),
    Case("intr-npy-line", ("detect", "line.npy", "--intrinsics", "500,500,40,30"), "2-d"),
    Case("intr-bomb", ("detect", "bomb.png", "--intrinsics", "500,500,40,30"), "limit"),
    Case("intr-big", ("detect", "big.png", "--intrinsics", "500,500,40,30"), "limit"),
    Case("intr-text", ("detect", "h8.png", "--intrinsics", "1,2,3"), "fx,fy,cx,cy"),
    Case("intr-nan", ("detect", "h8.png", "--intrinsics", "nan,1,1,1"), "finite"),
    Case("intr-zero", ("detect", "h8.png", "--intrinsics", "0,0,1,1"), "finite"),
    # ---------------------------------------------------------------- sim
    Case("sim-seed", ("sim", "--seed", "-1"), "--seed"),
    Case("sim-video-no-pick", ("sim", "--video", "v.mp4"), "--pick"),
    Case("sim-json-fifo", ("sim", "--json", "fifo"), "fifo"),
    Case("sim-depth-dir", ("sim", "--depth", "adir"), "directory"),
    Case("sim-rgb-under-file", ("sim", "--rgb", "afile/x.png"), "not a directory"),
    Case("sim-spec-empty-name", ("sim", "--parts", ":3"), "bad part spec"),
    Case("sim-count-negative", ("sim", "--parts", "u_bolt:-1"), "0..200"),
    Case("sim-shape", ("sim", "--parts", "nope:3"), "unknown part shape"),
    Case("sim-count", ("sim", "--parts", "u_bolt:999"), "0..200"),
    Case("sim-count-text", ("sim", "--parts", "u_bolt:many"), "integer"),
    Case("part-deep", ("sim", "--parts", "deep.json:1"), "nested too deeply"),
    Case("part-flat", ("sim", "--parts", "part_flat.json:1"), "coincide"),
    Case("part-nan", ("sim", "--parts", "part_nan.json:1"), "non-finite"),
    Case("part-text", ("sim", "--parts", "part_text.json:1"), "numbers"),
    Case("part-binary", ("sim", "--parts", "binary.json:1"), "not valid json"),
    # ---------------------------------------------------------------- bench
    Case("bench-no-task", ("bench",), "--task"),
    Case("bench-seed", ("bench", "--task", "empty", "--seed", "-1"), "--seed"),
    Case("bench-workers", ("bench", "--task", "empty", "--workers", "0"), "--workers"),
    Case("bench-parts", ("bench", "--task", "empty", "--parts", "0"), "--parts"),
    Case("bench-episodes", ("bench", "--task", "empty", "--episodes", "0"), "--episodes"),
    Case("bench-attempts", ("bench", "--task", "empty", "--attempts", "0"), "--attempts"),
    Case("bench-shape", ("bench", "--task", "empty", "--shapes", "nope"), "unknown part shape"),
    Case("bench-policy", ("bench", "--task", "empty", "--policy", "nope"), "nope"),
    Case("bench-json-fifo", ("bench", "--task", "empty", "--json", "fifo"), "fifo"),
    Case("bench-json-foreign", ("bench", "--task", "empty", "--json", "foreign.json"), "--force"),
    Case("bench-json-dir", ("bench", "--task", "empty", "--json", "adir"), "directory"),
    Case("bench-report-file", ("bench", "--task", "empty", "--report", "afile"), "not a directory"),
    Case("bench-resume-dir", ("bench", "--resume", "adir"), "directory"),
    Case("bench-resume-binary", ("bench", "--resume", "binary.json"), "not a benchmark log"),
    Case("bench-resume-missing", ("bench", "--resume", "nope.json"), "no such"),
    Case("bench-resume-foreign", ("bench", "--resume", "foreign.json"), "not a benchmark log"),
    Case("bench-resume-edited", ("bench", "--resume", "edited.json"), "not a benchmark log"),
    Case("bench-resume-stranger", ("bench", "--resume", "stranger.json"), "not in the plan"),
    Case(
        "bench-resume-json-foreign",
        ("bench", "--resume", "log.json", "--json", "foreign.json"),
        "--force",
    ),
    Case(
        "bench-ray-unreachable",
        ("bench", "--task", "empty", "--backend", "ray", "--ray-address", "127.0.0.1:1"),
        "cannot reach",
    ),
    Case("demo-out-file", ("demo", "--out", "afile"), "not a directory"),
    Case("demo-parts", ("demo", "--out", "adir", "--parts", "0"), "--parts"),
    Case("bench-shapes-empty", ("bench", "--task", "empty", "--shapes", ","), "empty"),
    Case("bench-attempts-neg", ("bench", "--task", "replenish", "--attempts", "-5"), "--attempts"),
    Case("perception-images-file", ("bench", "perception", "--images", "afile"), "no such folder"),
    Case("decide-policy", ("bench", "decide", "--policy", "nope"), "unknown policy"),
    Case("perception-repeats", ("bench", "perception", "--repeats", "0"), "--repeats"),
    Case("decide-parts", ("bench", "decide", "--parts", "0"), "--parts"),
    Case("decide-seed", ("bench", "decide", "--seed", "-1"), "--seed"),
    Case("decide-repeats", ("bench", "decide", "--repeats", "0"), "--repeats"),
    # ---------------------------------------------------------------- collect / data
    Case("collect-max-attempts", ("collect", "--out", "new", "--max-attempts", "0"), "--max-"),
    Case("collect-part-deep", ("collect", "--out", "new", "--shapes", "deep.json"), "nested"),
    Case("collect-out-file", ("collect", "--out", "afile"), "not a directory"),
    Case("collect-seed", ("collect", "--out", "new", "--seed", "-1"), "--seed"),
    Case("collect-parts", ("collect", "--out", "new", "--parts", "0"), "--parts"),
    Case("collect-size", ("collect", "--out", "new", "--size", "16"), "--size"),
    Case("collect-episodes", ("collect", "--out", "new", "--episodes", "0"), "--episodes"),
    Case("collect-workers", ("collect", "--out", "new", "--workers", "0"), "--workers"),
    Case("collect-over-dataset", ("collect", "--out", "ds_damaged"), "already holds"),
    Case("collect-over-shards", ("collect", "--out", "shards_only"), "no manifest.json"),
    Case("resume-file", ("collect", "--out", "afile", "--resume"), "not a directory"),
    Case("resume-missing", ("collect", "--out", "nope", "--resume"), "no such"),
    Case("resume-empty-dir", ("collect", "--out", "adir", "--resume"), "no manifest"),
    Case("resume-binary", ("collect", "--out", "ds_binary", "--resume"), "damaged"),
    Case("resume-foreign", ("collect", "--out", "ds_foreign", "--resume"), "not an untwine"),
    Case("resume-malformed", ("collect", "--out", "ds_malformed", "--resume"), "not an untwine"),
    Case("check-file", ("data", "check", "afile"), "not a dataset folder"),
    Case("check-missing", ("data", "check", "nope"), "no manifest"),
    Case("check-binary", ("data", "check", "ds_binary"), "damaged"),
    Case("check-deep", ("data", "check", "ds_deep"), "damaged"),
    Case("check-foreign", ("data", "check", "ds_foreign"), "not an untwine"),
    Case("check-malformed", ("data", "check", "ds_malformed"), "not an untwine"),
    Case("show-missing", ("data", "show", "nope"), "no such"),
    Case("show-damaged", ("data", "show", "ds_damaged"), "data check"),
    Case("show-out-fifo", ("data", "show", "ds_damaged", "--out", "fifo"), "fifo"),
    # ---------------------------------------------------------------- train
    Case("train-missing", ("train", "picknet", "--data", "nope"), "no such dataset"),
    Case("train-lr-nan", ("train", "picknet", "--data", "adir", "--lr", "nan"), "--lr"),
    Case("train-lr-neg", ("train", "picknet", "--data", "adir", "--lr", "-1"), "--lr"),
    Case("train-lr-huge", ("train", "picknet", "--data", "adir", "--lr", "1e30"), "--lr"),
    Case("train-batch", ("train", "pullnet", "--data", "adir", "--batch", "0"), "--batch"),
    Case("train-epochs", ("train", "picknet", "--data", "adir", "--epochs", "0"), "--epochs"),
    Case("train-size", ("train", "picknet", "--data", "adir", "--size", "33"), "--size"),
    Case("train-seed", ("train", "picknet", "--data", "adir", "--seed", "-1"), "--seed"),
    Case("train-limit", ("train", "picknet", "--data", "adir", "--limit", "0"), "--limit"),
    Case("train-out-file", ("train", "picknet", "--data", "adir", "--out", "afile"), "not a dir"),
    Case("train-resume-none", ("train", "picknet", "--data", "adir", "--resume"), "no checkpoint"),
    Case("train-init-none", ("train", "picknet", "--data", "adir", "--init", "nope"), "--init"),
    Case(
        "train-resume-bad",
        ("train", "picknet", "--data", "ds_damaged", "--out", "run", "--resume"),
        "not a readable safetensors",
    ),
    Case("train-damaged", ("train", "picknet", "--data", "ds_damaged"), "data check"),
)


def snapshot(d: Path) -> dict[str, tuple]:
    """Every path under ``d`` with its type, size and modification time."""
    out = {}
    for p in sorted(d.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(d))] = (st.st_mode, st.st_size, st.st_mtime_ns)
    return out


def run_case(case: Case, root: Path) -> tuple[int, str, dict, dict]:
    d = root / case.id
    d.mkdir()
    make_assets(d)
    before = snapshot(d)
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    try:
        r = subprocess.run(
            [sys.executable, "-m", "untwine.cli", *case.argv],
            cwd=d,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
            stdin=subprocess.DEVNULL,
        )
        rc, err = r.returncode, r.stderr
    except subprocess.TimeoutExpired:
        rc, err = -1, "timed out after 120 s"
    return rc, err, before, snapshot(d)


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[int, str, dict, dict]]:
    root = tmp_path_factory.mktemp("hostile")
    with ThreadPoolExecutor(max_workers=3) as pool:
        done = pool.map(lambda c: (c.id, run_case(c, root)), CASES)
        return dict(done)


def test_case_ids_are_unique() -> None:
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_input_gets_one_line(case: Case, results: dict) -> None:
    rc, err, before, after = results[case.id]
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("untwine: error: "), err
    assert case.says.lower() in lines[0].lower(), lines[0]
    assert after == before, sorted(set(after.items()) ^ set(before.items()))
