"""Property tests: whatever a part file or a depth file holds, the validators return a
valid object or raise the project's own one-line error, never anything else."""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays, scalar_dtypes
from PIL import Image

from untwine.errors import UntwineError
from untwine.sim.parts import MAX_RADIUS, MIN_RADIUS, PartShape, load_part_json, part_from_dict
from untwine.vision.depth import DepthFrame
from untwine.vision.io import image_size, load_depth

SETTINGS = settings(
    max_examples=int(os.environ.get("UNTWINE_FUZZ_EXAMPLES", "60")),
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**400), max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=30,
)
coords = st.one_of(
    st.floats(min_value=-0.2, max_value=0.2),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
)
skeletons = st.one_of(
    st.lists(st.lists(coords, min_size=3, max_size=3), max_size=12),
    st.lists(st.lists(coords, max_size=4), max_size=6),
    json_values,
)
parts = st.fixed_dictionaries(
    {"skeleton": skeletons, "radius": st.one_of(coords, json_values)},
    optional={
        "name": json_values,
        "closed": json_values,
        "density": st.one_of(st.floats(min_value=0, max_value=20000), json_values),
    },
)


def _valid_part(p: PartShape) -> None:
    assert p.skeleton.dtype == np.float32 and p.skeleton.ndim == 2 and p.skeleton.shape[1] == 3
    assert np.all(np.isfinite(p.skeleton))
    assert MIN_RADIUS <= p.radius <= MAX_RADIUS and math.isfinite(p.density)


@SETTINGS
@given(st.one_of(parts, json_values))
def test_any_part_document_gives_a_part_or_one_clear_error(doc: object) -> None:
    try:
        part = part_from_dict(doc, source="fuzz.json")
    except UntwineError as exc:
        assert "\n" not in str(exc)
        return
    _valid_part(part)


@SETTINGS
@given(st.binary(max_size=300) | parts.map(lambda d: json.dumps(d).encode()))
def test_any_part_file_gives_a_part_or_one_clear_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "part.json"
        path.write_bytes(data)
        try:
            part = load_part_json(path)
        except UntwineError as exc:
            assert "\n" not in str(exc)
            return
    _valid_part(part)


def test_a_good_part_file_loads(tmp_path: Path) -> None:
    """The property above is not vacuous: a sane part passes the same validator."""
    t = np.linspace(0, math.pi, 12)
    pts = np.stack([0.02 * np.cos(t), 0.02 * np.sin(t), 0 * t], axis=1)
    (tmp_path / "arc.json").write_text(json.dumps({"skeleton": pts.tolist(), "radius": 0.003}))
    _valid_part(load_part_json(tmp_path / "arc.json"))


sizes = st.one_of(st.floats(min_value=0.0, max_value=2.0), coords, json_values)
harnesses = st.fixed_dictionaries(
    {"trunk": st.one_of(st.floats(min_value=0.05, max_value=1.5), json_values)},
    optional={
        "name": json_values,
        "branches": st.one_of(
            st.lists(
                st.fixed_dictionaries({"at": sizes, "length": sizes}),
                max_size=4,
            ),
            json_values,
        ),
        "connectors": st.one_of(st.lists(st.lists(sizes, max_size=4), max_size=4), json_values),
        "radius": sizes,
        "spacing": sizes,
        "curl": st.one_of(st.floats(-50, 50), json_values),
        "young": st.one_of(st.floats(0, 1e9), json_values),
        "linear_density": sizes,
    },
)


def _valid_harness(h: object) -> None:
    from untwine.sim.harness import HarnessSpec

    assert isinstance(h, HarnessSpec)
    assert math.isfinite(h.trunk) and h.trunk > 0 and math.isfinite(h.total_length)
    assert h.radius > 0 and h.spacing > 0 and all(0 <= b.at <= h.trunk for b in h.branches)
    assert all(len(c) == 3 and min(c) > 0 for c in h.connectors)
    cables = h.cables()
    assert cables and all(np.all(np.isfinite(c)) for c in cables)


@SETTINGS
@given(st.one_of(harnesses, json_values))
def test_any_harness_document_gives_a_harness_or_one_clear_error(doc: object) -> None:
    from untwine.sim.harness import harness_from_dict

    try:
        harness = harness_from_dict(doc, source="fuzz.json")
    except UntwineError as exc:
        assert "\n" not in str(exc)
        return
    _valid_harness(harness)


@SETTINGS
@given(st.binary(max_size=300) | harnesses.map(lambda d: json.dumps(d).encode()))
def test_any_harness_file_gives_a_harness_or_one_clear_error(data: bytes) -> None:
    from untwine.sim.harness import load_harness_json

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "harness.json"
        path.write_bytes(data)
        for load in (load_harness_json, load_part_json):  # both readers take harness files
            try:
                harness = load(path)
            except UntwineError as exc:
                assert "\n" not in str(exc)
                continue
            _valid_harness(harness) if load is load_harness_json else None


def test_a_good_harness_file_loads(tmp_path: Path) -> None:
    """The properties above are not vacuous: a sane harness passes the same validator."""
    from untwine.sim.harness import load_harness_json

    doc = {
        "trunk": 0.6,
        "branches": [{"at": 0.3, "length": 0.2}],
        "connectors": [[0.02, 0.01, 0.008]],
    }
    (tmp_path / "h.json").write_text(json.dumps(doc))
    _valid_harness(load_harness_json(tmp_path / "h.json"))
    _valid_harness(load_part_json(tmp_path / "h.json"))


def _valid_frame(f: DepthFrame) -> None:
    assert f.data.dtype == np.float32 and f.data.ndim == 2
    valid = f.data[np.isfinite(f.data)]
    assert valid.size and float(valid.max() - valid.min()) > 0
    hm = f.height_map()
    assert hm.pixel_size is not None and hm.pixel_size > 0


depth_arrays = arrays(
    dtype=scalar_dtypes(),
    shape=array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=12),
)
scales = st.none() | st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([5e-4, 1e-3])


def _load(path: Path, **kw: object) -> None:
    try:
        frame = load_depth(path, **kw)  # type: ignore[arg-type]
    except UntwineError as exc:
        assert "\n" not in str(exc)
        return
    _valid_frame(frame)


@SETTINGS
@given(depth_arrays, scales)
def test_any_npy_array_gives_a_frame_or_one_clear_error(a: np.ndarray, ps: float | None) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "x.npy"
        np.save(path, a)
        _load(path, pixel_size=ps)
        with contextlib.suppress(UntwineError):
            image_size(path)


@SETTINGS
@given(
    st.dictionaries(
        st.sampled_from(["depth", "height", "K", "pixel_size", "other"]), depth_arrays, max_size=4
    ),
    scales,
)
def test_any_npz_gives_a_frame_or_one_clear_error(
    contents: dict[str, np.ndarray], ps: float | None
) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "x.npz"
        np.savez(path, **contents)
        _load(path, pixel_size=ps)


@SETTINGS
@given(
    arrays(
        dtype=st.sampled_from([np.uint8, np.uint16]),
        shape=array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=24),
    ),
    scales,
    scales,
)
def test_any_png_gives_a_frame_or_one_clear_error(
    a: np.ndarray, ps: float | None, hr: float | None
) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "x.png"
        Image.fromarray(a).save(path)
        _load(path, pixel_size=ps, height_range=hr)


@SETTINGS
@given(st.binary(max_size=400), st.sampled_from([".png", ".npy", ".npz", ".tif"]))
def test_any_bytes_give_one_clear_error(data: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{suffix}"
        path.write_bytes(data)
        _load(path, pixel_size=5e-4, height_range=0.13)
        with pytest.raises(UntwineError) if not data else contextlib.suppress(UntwineError):
            image_size(path)
