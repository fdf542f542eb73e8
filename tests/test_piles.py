"""Pile files: round trip, and one line for missing, foreign, damaged or stale files."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from untwine.errors import UntwineError
from untwine.sim import CellConfig, SimCell
from untwine.sim.piles import model_fingerprint, read_pile, write_pile


@pytest.fixture(scope="module")
def cell():
    c = SimCell()
    c.reset(["u_bolt:3"], seed=4)
    yield c
    c.close()


def test_round_trip_restores_the_state_exactly(cell, tmp_path: Path) -> None:
    path = tmp_path / "p.npz"
    write_pile(path, cell.get_state(), ["u_bolt:3"], 4, cell.model)
    pile = read_pile(path)
    assert pile.parts == ["u_bolt:3"] and pile.seed == 4
    assert np.array_equal(pile.state, cell.get_state())
    pile.check_model(cell.model)  # same model: accepted


def test_a_pile_of_other_physics_is_refused(cell, tmp_path: Path) -> None:
    path = tmp_path / "p.npz"
    write_pile(path, cell.get_state(), ["u_bolt:3"], 4, cell.model)
    base = CellConfig()
    other = SimCell(
        dataclasses.replace(base, physics=dataclasses.replace(base.physics, timestep=0.001))
    )
    other.reset_empty(["u_bolt:3"])
    try:
        assert model_fingerprint(other.model) != model_fingerprint(cell.model)
        with pytest.raises(UntwineError, match="saved from another model"):
            read_pile(path).check_model(other.model)
    finally:
        other.close()


@pytest.mark.parametrize("content", [b"", b"not a zip", None])
def test_bad_files_give_one_line(tmp_path: Path, content: bytes | None) -> None:
    path = tmp_path / "bad.npz"
    if content is None:
        np.savez(path, something=np.zeros(3))  # an npz, but not a pile
    else:
        path.write_bytes(content)
    with pytest.raises(UntwineError) as err:
        read_pile(path)
    assert "\n" not in str(err.value) and "bad.npz" in str(err.value)
    with pytest.raises(UntwineError, match="not found"):
        read_pile(tmp_path / "missing.npz")
