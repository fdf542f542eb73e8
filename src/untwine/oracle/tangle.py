"""How entangled a pile of harnesses is, from the cables' skeletons (top view).

For every pair of parts, the crossings of their cables seen from above, and
how many of those have each part on top. A pair that only lies stacked has
one part over the other at every crossing; a pair whose cables pass over and
under each other (``interlocked``) cannot be lifted apart vertically without
a crossing changing, which is what makes a direct lift carry a neighbour.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from untwine.oracle.crossings import find_crossings


@dataclass(frozen=True)
class PairTangle:
    """Parts ``a < b``: ``crossings`` in the top view, ``a_over`` of them with ``a`` on top."""

    a: int
    b: int
    crossings: int
    a_over: int

    @property
    def interlocked(self) -> bool:
        """Each part passes over the other somewhere."""
        return 0 < self.a_over < self.crossings

    def to_dict(self) -> dict:
        return {
            "a": self.a,
            "b": self.b,
            "crossings": self.crossings,
            "a_over": self.a_over,
            "interlocked": self.interlocked,
        }


def pair_tangles(cables: Sequence[tuple[int, np.ndarray]]) -> list[PairTangle]:
    """Pairwise crossing figures of the parts owning ``cables`` ((part, polyline) pairs, as
    ``SimCell.cable_skeletons`` gives them); pairs that never cross are left out."""
    owners = [int(p) for p, _ in cables]
    found = find_crossings([np.asarray(c, dtype=np.float64) for _, c in cables])
    counts: dict[tuple[int, int], list[int]] = {}
    for c in found:
        pa, pb = owners[c.a], owners[c.b]
        if pa == pb:
            continue
        key = (min(pa, pb), max(pa, pb))
        n = counts.setdefault(key, [0, 0])
        n[0] += 1
        n[1] += int(owners[c.over] == key[0])
    return [PairTangle(a, b, n, o) for (a, b), (n, o) in sorted(counts.items())]


def pile_summary(cables: Sequence[tuple[int, np.ndarray]]) -> dict:
    """Totals for a pile: crossing pairs, interlocked pairs, crossings, and the pairs."""
    pairs = pair_tangles(cables)
    return {
        "crossing_pairs": len(pairs),
        "interlocked_pairs": sum(p.interlocked for p in pairs),
        "crossings": sum(p.crossings for p in pairs),
        "pairs": [p.to_dict() for p in pairs],
    }
