"""The projection geometry under the supervisor: view frames, segments, the view spiral."""

from __future__ import annotations

import math

import numpy as np
import pytest

from untwine.errors import UntwineError
from untwine.oracle.crossings import annotate, segments_of, view_basis, view_directions


@pytest.mark.parametrize(
    ("direction", "e1"),
    [
        ((0, 0, 2), (1.0, 0.0, 0.0)),  # world x projected on the plane
        ((1, 0, 0), (0.0, 1.0, 0.0)),  # looking along x: world y instead
        ((0.9, 0.0, math.sqrt(1 - 0.81)), (0.0, 1.0, 0.0)),  # |d_x| = 0.9 already takes y
        ((0.6, 0.0, 0.8), (0.8, 0.0, -0.6)),
        ((0.0, 0.6, 0.8), (1.0, 0.0, 0.0)),
    ],
)
def test_view_basis_is_a_right_handed_frame_around_the_direction(direction, e1) -> None:
    b = view_basis(direction)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(b) == pytest.approx(1.0)
    np.testing.assert_allclose(b[2], d, atol=1e-12)
    np.testing.assert_allclose(b[0], e1, atol=1e-12)
    np.testing.assert_allclose(b[1], np.cross(d, e1), atol=1e-12)


def test_view_basis_rejects_bad_directions() -> None:
    for bad in ((1.0, 2.0), (math.nan, 0.0, 1.0), (0.0, 0.0, math.inf)):
        with pytest.raises(UntwineError, match="a view direction is a finite 3-vector, got"):
            view_basis(bad)
    with pytest.raises(UntwineError, match="^a view direction must not be the zero vector$"):
        view_basis((0.0, 0.0, 1e-10))
    np.testing.assert_allclose(view_basis((0.0, 0.0, 1e-9))[2], (0.0, 0.0, 1.0))


def test_segments_of_open_and_closed_polylines() -> None:
    p = np.arange(12, dtype=float).reshape(4, 3)
    start, end = segments_of(p, closed=False)
    np.testing.assert_array_equal(start, p[:-1])
    np.testing.assert_array_equal(end, p[1:])
    start, end = segments_of(p, closed=True)
    np.testing.assert_array_equal(start, p)
    np.testing.assert_array_equal(end, p[[1, 2, 3, 0]])  # the last segment joins the first point
    two = segments_of(p[:2].astype(int), closed=False)
    assert two[0].dtype == np.float64 and len(two[0]) == 1
    for bad in (np.zeros((5, 2)), np.zeros((1, 3)), np.zeros(3)):
        with pytest.raises(UntwineError, match="a skeleton is a"):
            segments_of(bad, closed=False)


def test_view_directions_are_the_fibonacci_spiral_of_the_cap() -> None:
    n, low = 10, 0.5
    d = view_directions(n, low)
    k = np.arange(n)
    np.testing.assert_allclose(d[:, 2], 1 - (k + 0.5) / n * (1 - math.sin(low)), atol=1e-12)
    golden = math.pi * (3 - math.sqrt(5))
    np.testing.assert_allclose(
        np.arctan2(d[:, 1], d[:, 0]) % (2 * math.pi), (k * golden) % (2 * math.pi), atol=1e-9
    )
    assert view_directions(1, 0.0).shape == (1, 3) and view_directions(3, 1.2).shape == (3, 3)
    with pytest.raises(UntwineError, match="need at least one view direction, got 0"):
        view_directions(0)
    for bad in (-0.1, math.pi / 2, 3.0):
        with pytest.raises(UntwineError, match=r"min elevation must be in \[0, pi/2\)"):
            view_directions(4, bad)


def test_annotation_lookups_and_dict() -> None:
    bottom = np.array([[-0.05, 0, 0.003], [0.05, 0, 0.003]])
    top = np.array([[0, -0.05, 0.009], [0, 0.05, 0.009]])
    far = np.array([[0.2, 0.2, 0.003], [0.25, 0.2, 0.003]])
    ann = annotate([bottom, top, far], direction=(0, 0, 2), parts=[0, 1])
    assert ann.untangled(1) and not ann.untangled(0) and ann.untangled(2)  # 2: not annotated
    (c,) = ann.crossings
    assert (c.sign(1), c.sign(0), c.sign(2)) == (1, -1, 0)
    assert ann.to_dict() == {
        "direction": [0.0, 0.0, 1.0],
        "plus": {"0": 0, "1": 1},
        "minus": {"0": 1, "1": 0},
        "n_crossings": 1,
    }


# ------------------------------------------------ closed loops, part subsets, counts
def _poly(*pts: tuple[float, float, float]) -> np.ndarray:
    return np.array(pts, dtype=np.float64)


def test_closed_loops_count_the_closing_segment_and_not_their_own_corners() -> None:
    from untwine.oracle.crossings import annotate, find_crossings, find_crossings_reference

    square = _poly((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0))
    # a bar crossing only the closing segment (0, 1) -> (0, 0) of the square
    bar = _poly((-0.5, 0.5, 0.1), (0.2, 0.5, 0.1))
    for find in (find_crossings, find_crossings_reference):
        assert len(find([square, bar], closed=[True, False])) == 1
        assert find([square, bar]) == []  # open: the closing segment is not there
        # a closed square has no self-crossing (its first and last segments meet at a corner)
        assert find([square], closed=[True], include_self=True) == []
    # a closed figure eight crosses itself once
    eight = _poly((0, 0, 0), (1, 1, 0.01), (1, 0, 0.02), (0, 1, 0.03))
    for find in (find_crossings, find_crossings_reference):
        assert len(find([eight], closed=[True], include_self=True)) == 1
    a = annotate([eight], closed=[True], include_self=True)
    assert a.plus == {0: 1} and a.minus == {0: 1}
    # an open wire crossing itself three times counts three on each side
    knot = _poly(
        (0, 0, 0), (2, 2, 0.01), (2, 0, 0.02), (0, 2, 0.03), (0, 0.5, 0.04), (2, 0.5, 0.05)
    )
    assert len(find_crossings([knot], include_self=True)) == 3
    a = annotate([knot], include_self=True)
    assert a.plus == {0: 3} and a.minus == {0: 3}


def test_parts_limit_the_crossings_and_counts_add_up() -> None:
    from untwine.oracle.crossings import annotate, find_crossings, find_crossings_reference

    top = _poly((0, 0.5, 0.2), (3, 0.5, 0.2))  # over both bars
    left = _poly((0.5, 0, 0), (0.5, 1, 0))
    right = _poly((2.5, 0, 0), (2.5, 1, 0))
    sk = [top, left, right]
    for find in (find_crossings, find_crossings_reference):
        assert {(c.a, c.b) for c in find(sk)} == {(0, 1), (0, 2)}
        assert {(c.a, c.b) for c in find(sk, parts=[0, 2])} == {(0, 2)}
    a = annotate(sk)
    assert a.plus == {0: 2, 1: 0, 2: 0} and a.minus == {0: 0, 1: 1, 2: 1}
    assert a.parts == (0, 1, 2) and len(a.crossings) == 2
    b = annotate(sk, parts=[2, 0, 0])
    assert b.parts == (0, 2) and b.plus == {0: 1, 2: 0} and b.minus == {0: 0, 2: 1}
    tilted = annotate(sk, direction=(0.0, 3.0, 4.0))
    assert tilted.direction == pytest.approx((0.0, 0.6, 0.8))


def test_bad_part_indices_and_closed_flags_name_the_range() -> None:
    from untwine.errors import UntwineError
    from untwine.oracle.crossings import find_crossings

    sk = [_poly((0, 0, 0), (1, 0, 0)), _poly((0, 1, 0), (1, 1, 0))]
    with pytest.raises(UntwineError, match=r"^part index 2 out of range \(0\.\.1\)$"):
        find_crossings(sk, parts=[2])
    with pytest.raises(UntwineError, match="^2 skeletons but 1 closed flags$"):
        find_crossings(sk, closed=[True])
