"""Pile files: a saved simulator state with the part specs, seed and physics that made it.

One ``.npz`` (no pickles): ``format``, ``parts`` (JSON list of part specs),
``seed``, ``state`` (``SimCell.get_state()``, float64) and ``model`` (a
fingerprint of the compiled model's physics). ``untwine sim --save-pile`` and
``untwine bench --task actions`` write them; loading one into a cell whose
model differs (other parts, or physics changed since) is refused with one
line instead of silently running the old state under new physics.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from untwine.errors import UntwineError
from untwine.files import atomic_write

PILE_FORMAT = "untwine-pile-1"

_PHYSICS_FIELDS = (
    "body_mass",
    "body_inertia",
    "dof_damping",
    "dof_frictionloss",
    "dof_armature",
    "jnt_stiffness",
    "geom_size",
    "geom_friction",
    "geom_solref",
    "geom_solimp",
    "eq_type",
    "eq_solref",
    "flex_radius",
    "flex_friction",
    "flex_stiffness",
    "flex_damping",
    "flexedge_length0",
)


def model_fingerprint(model: Any) -> str:
    """A short hash of a compiled MuJoCo model's sizes, options and physical parameters."""
    h = hashlib.sha1()
    h.update(f"{model.nq} {model.nv} {model.nbody} {model.ngeom} {model.neq}".encode())
    opt = model.opt
    h.update(np.array([opt.timestep, opt.integrator, opt.solver, opt.iterations]).tobytes())
    h.update(np.asarray(opt.gravity, dtype=np.float64).tobytes())
    for name in _PHYSICS_FIELDS:
        value = getattr(model, name, None)
        if value is not None:
            h.update(name.encode())
            h.update(np.ascontiguousarray(value).tobytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Pile:
    parts: list[str]
    seed: int
    state: np.ndarray
    model: str
    path: Path

    def check_model(self, model: Any) -> None:
        """Raise unless ``model`` is the one this pile was saved from."""
        if self.model and self.model != model_fingerprint(model):
            raise UntwineError(
                f"pile file {str(self.path)!r} was saved from another model (its parts or the "
                "cell's physics differ): generate the pile again"
            )


def write_pile(
    path: str | Path, state: np.ndarray, parts: list[str], seed: int, model: Any
) -> None:
    """Write a pile file atomically (a crash leaves the old file or none, never half)."""
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.savez(
            f,
            format=np.array(PILE_FORMAT),
            parts=np.array(json.dumps([str(p) for p in parts])),
            seed=np.array(int(seed)),
            state=np.asarray(state, dtype=np.float64),
            model=np.array(model_fingerprint(model)),
        )


def read_pile(path: str | Path) -> Pile:
    """Read a pile file; a missing, foreign or damaged file raises one line."""
    p = Path(path)
    if not p.is_file():
        raise UntwineError(f"pile file {str(p)!r} not found")
    try:
        with np.load(p, allow_pickle=False) as z:
            if "format" not in z or str(z["format"]) != PILE_FORMAT:
                raise UntwineError(f"{str(p)!r} is not an untwine pile ({PILE_FORMAT})")
            parts = json.loads(str(z["parts"]))
            if not isinstance(parts, list) or not all(isinstance(x, str) for x in parts):
                raise ValueError("parts must be a list of part specs")
            state = np.asarray(z["state"], dtype=np.float64)
            if state.ndim != 1 or not np.all(np.isfinite(state)):
                raise ValueError("state must be a finite 1-D array")
            return Pile(
                parts=parts,
                seed=int(z["seed"]),
                state=state,
                model=str(z["model"]) if "model" in z else "",
                path=p,
            )
    except UntwineError:
        raise
    except (OSError, ValueError, KeyError, EOFError, json.JSONDecodeError) as exc:
        raise UntwineError(f"cannot read pile file {str(p)!r}: {exc}") from None
