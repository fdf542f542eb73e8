"""Parallel-jaw gripper model and the grasp type that perception outputs.

Conventions (height-map frame, seen from above): pixel u grows along world +x,
pixel v along world -y. ``yaw`` is the direction in which the jaws close,
measured in the world x-y plane from +x towards +y, in [0, pi) because a
parallel-jaw grasp is symmetric under a half turn. In pixel coordinates the
closing direction is therefore (cos yaw, -sin yaw).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from untwine.errors import UntwineError


@dataclass(frozen=True)
class GripperModel:
    """A parallel-jaw gripper in metres.

    ``finger_width`` is the finger's extent along the jaw (perpendicular to
    closing), ``finger_thickness`` its extent along the closing direction,
    ``max_opening`` the largest gap between the inner finger faces and
    ``insertion_depth`` how far the fingers reach below the palm, i.e. how deep
    they can go into the pile before the palm would touch it.
    """

    finger_width: float = 0.010
    finger_thickness: float = 0.006
    max_opening: float = 0.045
    insertion_depth: float = 0.020

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value <= 0:
                raise UntwineError(
                    f"gripper {name} must be a positive length in metres, got {value}"
                )
            if value > 1.0:
                raise UntwineError(f"gripper {name} of {value} m is absurd (more than 1 m)")

    @property
    def footprint(self) -> float:
        """Outer length of the open gripper along the closing direction."""
        return self.max_opening + 2.0 * self.finger_thickness


@dataclass(frozen=True)
class Grasp:
    """One ranked grasp on a height map.

    ``u, v`` pixel of the grasp centre in the height map the detector was
    given; ``yaw`` closing direction (radians, see module doc); ``width``
    opening needed in metres; ``height`` fingertip height above the bin floor
    in metres when closing; ``score`` in [0, 1] (higher is better);
    ``position`` world (x, y, z) of the grasp centre when known.
    """

    u: float
    v: float
    yaw: float
    width: float
    height: float
    score: float
    position: tuple[float, float, float] | None = None

    def to_dict(self) -> dict:
        d = {
            "u": float(self.u),
            "v": float(self.v),
            "yaw": float(self.yaw),
            "width": float(self.width),
            "height": float(self.height),
            "score": float(self.score),
        }
        if self.position is not None:
            d["position"] = [float(x) for x in self.position]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Grasp:
        pos = d.get("position")
        return cls(
            float(d["u"]),
            float(d["v"]),
            float(d["yaw"]),
            float(d["width"]),
            float(d["height"]),
            float(d["score"]),
            tuple(float(x) for x in pos) if pos is not None else None,  # type: ignore[arg-type]
        )
