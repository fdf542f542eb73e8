"""Part catalog, JSON parts and the Action/Outcome contract (no physics)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from untwine.cell import Action, Outcome, failure_label
from untwine.errors import UntwineError
from untwine.sim.parts import expand_parts, get_shape, load_part_json, parse_part_spec, shape_names
from untwine.vision.depth import CameraIntrinsics, DepthFrame
from untwine.vision.grasp import Grasp


def test_catalog_has_required_shapes_and_tags() -> None:
    seen, unseen = shape_names("seen"), shape_names("unseen")
    assert {"u_bolt", "s_hook", "c_ring"} <= set(seen)
    assert len(seen) >= 6 and len(unseen) >= 3
    assert len(set(seen) & set(shape_names("planar"))) >= 4
    assert len(set(seen) & set(shape_names("nonplanar"))) >= 2
    for name in shape_names():
        s = get_shape(name)
        assert 0.05 <= s.extent <= 0.10, name
        assert 0.004 <= 2 * s.radius <= 0.008, name
        assert s.skeleton.dtype == np.float32


def test_unknown_shape_lists_known() -> None:
    with pytest.raises(UntwineError, match="u_bolt"):
        get_shape("nope")


def test_spec_parsing() -> None:
    shape, n = parse_part_spec("u_bolt:20")
    assert shape.name == "u_bolt" and n == 20
    assert len(expand_parts(["u_bolt:2", "s_hook:3"])) == 5
    with pytest.raises(UntwineError):
        parse_part_spec("u_bolt:many")


def _write(tmp_path, d: dict) -> str:
    p = tmp_path / "p.json"
    p.write_text(json.dumps(d))
    return str(p)


def test_json_part_ok_and_errors(tmp_path) -> None:
    good = {
        "name": "bar",
        "skeleton": [[0, 0, 0], [0.03, 0, 0], [0.06, 0.01, 0]],
        "radius": 0.003,
        "closed": False,
    }
    shape = load_part_json(_write(tmp_path, good))
    assert shape.name == "bar" and shape.density == pytest.approx(7850.0)
    assert len(expand_parts([_write(tmp_path, good) + ":4"])) == 4
    with pytest.raises(UntwineError, match="at least 2 points"):
        load_part_json(_write(tmp_path, {**good, "skeleton": [[0, 0, 0]]}))
    with pytest.raises(UntwineError, match="absurd"):
        load_part_json(_write(tmp_path, {**good, "radius": 3.0}))
    with pytest.raises(UntwineError, match="absurd"):
        load_part_json(_write(tmp_path, {**good, "skeleton": [[0, 0, 0], [6, 0, 0]]}))
    crossing = {**good, "skeleton": [[0, 0, 0], [0.06, 0.06, 0], [0.06, 0, 0], [0, 0.06, 0]]}
    with pytest.raises(UntwineError, match="intersects itself"):
        load_part_json(_write(tmp_path, crossing))
    with pytest.raises(UntwineError, match="not found"):
        load_part_json(str(tmp_path / "missing.json"))


def test_action_roundtrip_and_validation() -> None:
    a = Action("pull", 0.01, -0.02, 0.003, yaw=0.3, width=0.02, pull_angle=1.0, pull_distance=0.04)
    assert Action.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    with pytest.raises(UntwineError, match="pick"):
        Action("throw", 0, 0, 0)  # type: ignore[arg-type]
    with pytest.raises(UntwineError, match="weld"):
        Action("pick", 0, 0, 0, lift="magic")


def test_action_from_grasp_uses_height_map_geometry() -> None:
    k = CameraIntrinsics.from_fov(np.deg2rad(30), 64, 64)
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[2, 3] = 0.5
    frame = DepthFrame(np.full((64, 64), 0.5, np.float32), intrinsics=k, pose=pose)
    hmap = frame.height_map(floor_depth=0.5)
    g = Grasp(u=10, v=20, yaw=0.4, width=0.01, height=0.002, score=0.9)
    a = Action.from_grasp(g, hmap)
    expect = hmap.grasp_to_world(10, 20, 0.002)
    assert np.allclose(a.position, expect)
    assert a.z == pytest.approx(0.002)
    assert a.yaw == pytest.approx(0.4)


def test_outcome_json() -> None:
    o = Outcome(
        action=Action("pick", 0, 0, 0),
        moved=[1],
        destinations={0: "main", 1: "goal"},
        transported=[1],
        force=np.zeros((3, 7), np.float32),
        failure=failure_label(1),
    )
    d = json.loads(json.dumps(o.to_dict()))
    assert d["failure"] is None and d["destinations"]["1"] == "goal"
    assert failure_label(0) == "A" and failure_label(2) == "B"
