"""Attempt-level checkpoints of benchmark episodes: a long episode resumes where it stopped.

A benchmark log keeps finished episodes; an emptying episode of 40 harnesses is hours of
attempts, and without this an interrupted run lost all of them. With a log ``OUT.json``,
every episode of a harness task (the runner decides: ``commands.run_tasks``) writes
``OUT.episodes/<hash>.npz`` after its pile is made and after every attempt (atomically:
the old checkpoint or the new one, never half), and the runner deletes it once the
finished episode is in the log. An episode that starts and finds its
checkpoint continues from it:

- the simulator state after the last finished attempt (``SimCell.get_state``), refused
  when the cell's model differs (other parts or physics changed since, as pile files are);
- the attempt records so far, which the policy sees again through ``observe_outcome``
  (a policy's memory across attempts, e.g. algorithm 4's thresholds, comes from them);
- the random generators of the policy and the cell;
- the wall and CPU seconds spent so far, added to the episode's totals.

A resumed episode continues from the same state, not bit for bit as an uninterrupted one
would (which parts sleep is not in MuJoCo's state: ``SimCell.set_state`` wakes them all).
One ``.npz`` per episode, no pickles: ``format``, ``key``, ``spec`` (JSON), ``model``
(the fingerprint of ``sim.piles``), ``state`` (float64), ``records``, ``rngs`` and
``meta`` (JSON).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from untwine.cell import AttemptRecord
from untwine.errors import UntwineError
from untwine.files import atomic_write

CHECKPOINT_FORMAT = "untwine-episode-checkpoint-1"


def checkpoint_folder(log: str | Path) -> Path:
    """Where the episodes of the benchmark log ``log`` keep their checkpoints."""
    p = Path(log)
    return p.with_name(f"{p.stem}.episodes")


def checkpoint_path(folder: str | Path, key: str) -> Path:
    """The checkpoint file of episode ``key`` (its key may hold any characters)."""
    return Path(folder) / f"{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"


@dataclass
class Checkpoint:
    """An episode between two attempts."""

    key: str
    spec: dict[str, Any]
    model: str
    state: np.ndarray
    records: list[AttemptRecord] = field(default_factory=list)
    rngs: dict[str, Any] = field(default_factory=dict)
    """``bit_generator.state`` of the policy's (``policy``) and the cell's (``cell``)
    generators."""
    meta: dict[str, Any] = field(default_factory=dict)
    """``parts_at_start``, ``part``, ``settle_s``, ``wall_s`` and ``cpu_s`` so far."""


def write_checkpoint(path: str | Path, ck: Checkpoint) -> None:
    """Write ``ck`` atomically (a crash leaves the previous checkpoint whole)."""
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.savez(
            f,
            format=np.array(CHECKPOINT_FORMAT),
            key=np.array(ck.key),
            spec=np.array(json.dumps(ck.spec)),
            model=np.array(ck.model),
            state=np.asarray(ck.state, dtype=np.float64),
            records=np.array(json.dumps([r.to_dict() for r in ck.records])),
            rngs=np.array(json.dumps(ck.rngs)),
            meta=np.array(json.dumps(ck.meta)),
        )


def read_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint; a foreign or damaged file raises one line."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            if "format" not in z or str(z["format"]) != CHECKPOINT_FORMAT:
                raise UntwineError(f"{p} is not an untwine episode checkpoint")
            state = np.asarray(z["state"], dtype=np.float64)
            if state.ndim != 1 or not np.all(np.isfinite(state)):
                raise ValueError("state must be a finite 1-D array")
            return Checkpoint(
                key=str(z["key"]),
                spec=json.loads(str(z["spec"])),
                model=str(z["model"]),
                state=state,
                records=[AttemptRecord.from_dict(d) for d in json.loads(str(z["records"]))],
                rngs=json.loads(str(z["rngs"])),
                meta=json.loads(str(z["meta"])),
            )
    except UntwineError:
        raise
    except (OSError, ValueError, KeyError, TypeError, EOFError, json.JSONDecodeError) as exc:
        raise UntwineError(f"cannot read episode checkpoint {p}: {exc}") from None


def remove_checkpoint(folder: str | Path, key: str) -> None:
    """Delete episode ``key``'s checkpoint (its result is in the log now), and the folder
    once it is empty."""
    path = checkpoint_path(folder, key)
    # a checkpoint left behind costs nothing: the log has the episode
    with contextlib.suppress(OSError):
        path.unlink(missing_ok=True)
        if not any(path.parent.iterdir()):
            path.parent.rmdir()


def clear_checkpoints(folder: str | Path) -> None:
    """Delete every checkpoint in ``folder`` (a run that replaces its log starts afresh)."""
    p = Path(folder)
    if not p.is_dir():
        return
    for f in p.glob("*.npz"):
        f.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        p.rmdir()
