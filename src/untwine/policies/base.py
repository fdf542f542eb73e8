"""What every policy is: ``act(observation) -> Action | None`` plus what it looked at."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from untwine.cell import Action, Observation
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel


@dataclass
class Decision:
    """The last decision of a policy: its action, grasp, maps and compute time."""

    action: Action | None = None
    grasp: Grasp | None = None
    candidates: list[Grasp] = field(default_factory=list)
    maps: dict[str, np.ndarray] = field(default_factory=dict)
    height_map: DepthFrame | None = None
    roi: np.ndarray | None = None
    compute_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


class Policy:
    """Base class. Subclasses implement :meth:`decide`; :meth:`act` times it."""

    name = "policy"
    needs_state = False

    def __init__(self, gripper: GripperModel | None = None, seed: int = 0) -> None:
        self.gripper = gripper or GripperModel()
        self.rng = np.random.default_rng(seed)
        self.last = Decision()

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (policies with memory forget it here)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, obs: Observation, cell: Any = None) -> Action | None:
        t0 = time.perf_counter()
        decision = self.decide(obs, cell)
        decision.compute_s = time.perf_counter() - t0
        self.last = decision
        return decision.action

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        raise NotImplementedError
