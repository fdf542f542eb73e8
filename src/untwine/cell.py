"""The seam between software and hardware: actions, outcomes, attempt records, ``Cell``.

Nothing here imports MuJoCo: a real robot cell implements :class:`Cell` with its
own drivers, :class:`untwine.sim.SimCell` implements it in simulation.

World frame: metres, z up, the main bin's floor centre at the origin
(``z = 0`` is the floor the parts lie on). Yaw angles follow
:mod:`untwine.vision.grasp`: the direction in which the jaws close, measured in
the x-y plane from +x towards +y.

Observation: :meth:`Cell.observe` returns the top-down depth frame of one bin;
:meth:`Cell.observe_full` returns an :class:`Observation` that adds the
per-pixel part-id mask (-1 for background) where the cell knows it (simulation)
and ``None`` where it does not (a real camera).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np

from untwine.errors import UntwineError
from untwine.files import jsonable

if TYPE_CHECKING:
    from untwine.vision.depth import DepthFrame
    from untwine.vision.grasp import Grasp

ActionKind = Literal[
    "pick", "drop", "pull", "a_dl", "a_h", "a_hs", "a_f", "a_fs", "a_tf", "a_tfs", "loop"
]


@dataclass(frozen=True)
class HarnessAction:
    """One of the seven post-grasp actions of thesis table 4.1: a helix of ``theta_h`` rad
    (0: a direct lift), then a two-way spin of ``theta_s`` rad, then transport to the goal
    bin. ``complexity`` 0..6; ``thesis_time`` s and ``thesis_success`` of 80 on the real
    robot (table 4.1)."""

    theta_h: float
    theta_s: float
    complexity: int
    thesis_time: float
    thesis_success: int


HARNESS_ACTIONS: dict[str, HarnessAction] = {
    "a_dl": HarnessAction(0.0, 0.0, 0, 1.2, 31),
    "a_h": HarnessAction(math.pi, 0.0, 1, 2.3, 47),
    "a_hs": HarnessAction(math.pi, math.pi / 2, 2, 2.8, 60),
    "a_f": HarnessAction(2 * math.pi, 0.0, 3, 5.0, 65),
    "a_fs": HarnessAction(2 * math.pi, math.pi / 2, 4, 5.5, 66),
    "a_tf": HarnessAction(4 * math.pi, 0.0, 5, 8.2, 70),
    "a_tfs": HarnessAction(4 * math.pi, math.pi / 2, 6, 8.7, 72),
}
LOOP_KIND = "loop"
"""A closed-loop attempt of thesis algorithm 3 (chapter 5): a jaw grasp whose lift and
transport the cell runs with force monitoring, swings, a regrasp and the two-way spin,
deciding on its own wrist trace with the thresholds the action carries
(:class:`LoopParams`, ``Action.loop``)."""
ACTION_KINDS: tuple[str, ...] = ("pick", "drop", "pull", *HARNESS_ACTIONS, LOOP_KIND)
BINS: tuple[str, ...] = ("main", "buffer", "goal")
LIFT_MODES: tuple[str, ...] = ("gripper", "weld")
DESTINATIONS: tuple[str, ...] = ("goal", "buffer", "main", "outside")


MAX_SHAKE = 20
"""The most shake cycles an action may ask for."""
SHAKE_KINDS: tuple[str, ...] = ("pick", "drop", "pull")
"""The actions that may shake their load at the top of the lift."""


def check_shake(v: Any, name: str) -> int:
    """``v`` as shake cycles (a whole number 0..MAX_SHAKE), or one clear error
    naming ``name``; the Action field and the policies' setting share it."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise UntwineError(f"{name} is a whole number of cycles, got {v!r}")
    if not (0 <= v <= MAX_SHAKE):
        raise UntwineError(f"{name} must be 0-{MAX_SHAKE} cycles, got {v}")
    return v


def _whole(v: Any, name: str) -> int:
    """A whole number read from JSON (1.0 is 1; 1.5 and true are refused)."""
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not math.isfinite(v)
        or float(v) != int(v)
    ):
        raise UntwineError(f"action {name} is a whole number, got {v!r}")
    return int(v)


@dataclass(frozen=True)
class Action:
    """One motion primitive with its parameters (SI units, world frame).

    ``x, y, z``: the grasp centre; ``z`` is the fingertip height when the jaws
    close. ``yaw``: closing direction (radians). ``width``: jaw opening before
    closing (metres; ``None`` = fully open). ``bin``: the bin the grasp is in.
    ``pull_angle``/``pull_distance``: direction in the x-y plane (radians from
    +x) and length (metres) of a pull. ``lift``: ``"gripper"`` grasps with the
    parallel jaws; ``"weld"`` lifts the part under the grasp point directly,
    without the gripper (the thesis's simulated picking, for benchmarks; the
    simulator only).
    """

    kind: ActionKind
    x: float
    y: float
    z: float
    yaw: float = 0.0
    width: float | None = None
    bin: str = "main"
    pull_angle: float = 0.0
    pull_distance: float = 0.05
    lift: str = "gripper"
    place_limit: float | None = None
    """Force recovery (thesis 4.4.4; harness actions): after the lift, when the wrist F_z
    held still (:func:`needs_recovery` on the measured trace) exceeds this many newtons,
    more than one part hangs from the gripper, and the load goes back into
    :attr:`recover_bin` instead of the goal bin. None: always to the goal bin."""
    recover_bin: str | None = None
    """Where force recovery puts a load of several parts (None: back into the bin it came
    from, as the thesis's 4.4.4 does; ``"buffer"``: into the buffer bin, a drop)."""
    loop: LoopParams | None = None
    """A ``loop`` action's thresholds and swing (algorithm 3; None: the thesis's initial
    values); only a ``loop`` action has them."""
    shake: int = 0
    """A pick, a drop or a pull: cycles of a horizontal shake of the held load at the top of the
    lift, before it is carried away (``sim.primitives.grasp.shake_held``; 0: the thesis's
    motions: a drop separates by the fall alone)."""

    def __post_init__(self) -> None:
        if self.kind not in ACTION_KINDS:
            raise UntwineError(
                f"unknown action kind {self.kind!r}; known: {', '.join(ACTION_KINDS)}"
            )
        for what, name in (("bin", self.bin), ("recover_bin", self.recover_bin)):
            if name is not None and name not in BINS:
                raise UntwineError(f"unknown {what} {name!r}; known: {', '.join(BINS)}")
        if self.lift not in LIFT_MODES:
            raise UntwineError(f"unknown lift mode {self.lift!r}; known: {', '.join(LIFT_MODES)}")
        for name in ("x", "y", "z", "yaw", "pull_angle", "pull_distance"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise UntwineError(f"action {name} must be finite, got {v}")
            if name in ("x", "y", "z") and abs(v) > 5.0:
                raise UntwineError(f"action {name} = {v} m is absurd (more than 5 m)")
        if self.width is not None and not (0.0 <= float(self.width) <= 1.0):
            raise UntwineError(f"action width must be in [0, 1] m, got {self.width}")
        if not (0.0 <= float(self.pull_distance) <= 1.0):
            raise UntwineError(f"pull distance must be in [0, 1] m, got {self.pull_distance}")
        if self.place_limit is not None and not (0.0 < float(self.place_limit) < 1e3):
            raise UntwineError(f"place limit must be in (0, 1000) N, got {self.place_limit}")
        check_shake(self.shake, "action shake")
        if self.shake and self.kind not in SHAKE_KINDS:
            raise UntwineError(f"only a pick, a drop or a pull shakes its load, not {self.kind!r}")
        if self.loop is not None and self.kind != LOOP_KIND:
            raise UntwineError(f"only a loop action has loop parameters, not {self.kind!r}")
        if self.kind == LOOP_KIND and self.loop is None:
            object.__setattr__(self, "loop", LoopParams())

    @property
    def loop_params(self) -> LoopParams:
        """The loop parameters of a ``loop`` action (the thesis's initial ones by default)."""
        return self.loop or LoopParams()

    @property
    def position(self) -> tuple[float, float, float]:
        return (float(self.x), float(self.y), float(self.z))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "x": float(self.x),
            "y": float(self.y),
            "z": float(self.z),
            "yaw": float(self.yaw),
            "width": None if self.width is None else float(self.width),
            "bin": self.bin,
            "pull_angle": float(self.pull_angle),
            "pull_distance": float(self.pull_distance),
            "lift": self.lift,
            **({} if self.place_limit is None else {"place_limit": float(self.place_limit)}),
            **({} if self.recover_bin is None else {"recover_bin": self.recover_bin}),
            **({} if self.loop is None else {"loop": self.loop.to_dict()}),
            **({"shake": self.shake} if self.shake else {}),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Action:
        try:
            width = d.get("width")
            return cls(
                kind=d["kind"],
                x=float(d["x"]),
                y=float(d["y"]),
                z=float(d["z"]),
                yaw=float(d.get("yaw", 0.0)),
                width=None if width is None else float(width),
                bin=str(d.get("bin", "main")),
                pull_angle=float(d.get("pull_angle", 0.0)),
                pull_distance=float(d.get("pull_distance", 0.05)),
                lift=str(d.get("lift", "gripper")),
                place_limit=None if d.get("place_limit") is None else float(d["place_limit"]),
                recover_bin=None if d.get("recover_bin") is None else str(d["recover_bin"]),
                loop=None if d.get("loop") is None else LoopParams.from_dict(d["loop"]),
                shake=_whole(d.get("shake", 0), "shake"),
            )
        except KeyError as exc:
            raise UntwineError(f"action is missing the field {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise UntwineError(f"action has a bad value: {exc}") from None

    @classmethod
    def from_grasp(
        cls,
        grasp: Grasp,
        hmap: DepthFrame,
        kind: ActionKind = "pick",
        bin: str = "main",
        margin: float = 0.0,
        **params: Any,
    ) -> Action:
        """Build an action from a perceived grasp and the height map it was found on.

        ``hmap.grasp_to_world(u, v, height)`` gives the world grasp point;
        ``margin`` widens the perceived opening (FGE's width already has clearance).
        """
        p = np.asarray(hmap.grasp_to_world(grasp.u, grasp.v, grasp.height), dtype=np.float64)
        width = params.pop("width", float(grasp.width) + 2.0 * margin)
        return cls(
            kind=kind,
            x=float(p[0]),
            y=float(p[1]),
            z=float(p[2]),
            yaw=float(grasp.yaw),
            width=width,
            bin=bin,
            **params,
        )


@dataclass
class Outcome:
    """What one executed action did.

    ``moved``: indices of the parts that left the bin the action was taken in;
    ``destinations``: for every part index (as a string key in JSON) where it
    ended: ``goal``, ``buffer``, ``main`` or ``outside``. ``transported``: the
    parts that reached the goal bin (pick/pull) or the buffer bin (drop).
    ``force``: (T, 7) float32 array of ``t, Fx, Fy, Fz, Tx, Ty, Tz`` at the
    wrist in the sensor frame, tared (the gripper's own weight removed), F_z
    positive when a load hangs from the hand. ``duration_s``: modelled
    execution time of the trajectory. ``failure``: ``"A"`` nothing transported,
    ``"B"`` several transported, ``None`` on success. ``valid``: ``False`` when
    the physics became invalid (never count such an episode). ``info["lifted"]``
    (a jaw grasp's pick, drop or pull): whether the hand held a load at the top of its
    lift (a real cell reads it off the wrist's load or the jaws' opening); a drop of the
    buffer bin into itself moves no part out of its bin, and this says that it changed the
    pile all the same.
    """

    action: Action
    moved: list[int] = field(default_factory=list)
    destinations: dict[int, str] = field(default_factory=dict)
    transported: list[int] = field(default_factory=list)
    force: np.ndarray = field(default_factory=lambda: np.zeros((0, 7), np.float32))
    duration_s: float = 0.0
    failure: str | None = None
    valid: bool = True
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.valid and self.failure is None

    @property
    def force_rate_hz(self) -> float:
        if len(self.force) < 2:
            return 0.0
        dt = float(np.median(np.diff(self.force[:, 0])))
        return 1.0 / dt if dt > 0 else 0.0

    def to_dict(self, with_force: bool = True) -> dict[str, Any]:
        d: dict[str, Any] = {
            "action": self.action.to_dict(),
            "moved": [int(i) for i in self.moved],
            "destinations": {str(k): v for k, v in self.destinations.items()},
            "transported": [int(i) for i in self.transported],
            "duration_s": float(self.duration_s),
            "failure": self.failure,
            "valid": bool(self.valid),
            "info": jsonable(self.info),
        }
        if with_force:
            d["force"] = {
                "columns": ["t", "fx", "fy", "fz", "tx", "ty", "tz"],
                "rate_hz": self.force_rate_hz,
                "data": np.round(self.force.astype(np.float64), 5).tolist(),
            }
        return d


SENSOR_HZ = 20.0
"""How often the thesis's closed loop read its F/T sensor."""
FILTER_WIDTH = 11
"""Median filter width over the readings (the thesis author's closed loop)."""
FILTER_HISTORY_S = FILTER_WIDTH / SENSOR_HZ
"""s of readings before a motion that the filter still holds when the motion starts: the
history a check of that motion reads with it (``since``)."""


def sensor_fz(
    t: np.ndarray,
    fz: np.ndarray,
    rate_hz: float = SENSOR_HZ,
    width: int = FILTER_WIDTH,
    since: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(times, filtered F_z) as the sensor reads a trace: the latest sample at every
    ``1 / rate_hz`` s, then a causal median over the last ``width`` readings.

    ``since``: the readings before this time are the filter's history only (the sensor
    streams on while the arm changes motion): the median runs over them, and only the
    filtered readings from ``since`` on are returned. Without it, a check of a motion that
    starts with a jerk reads its first raw sample unfiltered (a window of one)."""
    t = np.asarray(t, dtype=np.float64).ravel()
    fz = np.asarray(fz, dtype=np.float64).ravel()
    if t.shape != fz.shape:
        raise UntwineError(f"a force trace needs one time per reading: {t.size} vs {fz.size}")
    if rate_hz <= 0 or width < 1:
        raise UntwineError("the sensor rate and the filter width must be positive")
    ok = np.isfinite(t) & np.isfinite(fz)
    t, fz = t[ok], fz[ok]
    if t.size == 0:
        return np.zeros(0), np.zeros(0)
    if np.any(np.diff(t) < 0):
        raise UntwineError("a force trace's times must not go backwards")
    ticks = np.arange(t[0], t[-1] + 1e-9, 1.0 / rate_hz)
    idx = np.searchsorted(t, ticks, side="right") - 1
    raw = fz[idx]
    out = np.array([np.median(raw[max(0, i - width + 1) : i + 1]) for i in range(raw.size)])
    if since is not None:
        keep = ticks >= since - 1e-9
        return ticks[keep], out[keep]
    return ticks, out


def needs_recovery(t: np.ndarray, fz: np.ndarray, limit: float) -> bool:
    """Force recovery's test (thesis 4.4.4) on the wrist F_z (N, upwards load positive)
    measured while the lifted load is held still: True when the load still weighs more
    than ``limit``, i.e. more than one harness hangs from the gripper.

    The trace is read as the sensor reads it (:func:`sensor_fz`: 20 Hz, a median over
    the last 11 readings, so one spike is not a load) and the last third of the hold
    decides: a snag that lets go during the hold (a second harness sliding off) ends
    light and passes, a second harness that stays hooked does not.
    """
    _, f = sensor_fz(t, fz)
    if f.size == 0:
        return False
    return bool(np.median(f[-max(1, f.size // 3) :]) > limit)


@dataclass(frozen=True)
class LoopParams:
    """Algorithm 3's thresholds and swing, with algorithm 4's steps (thesis 5.3.1): what a
    ``loop`` action carries to the cell, so that a real cell runs the same loop."""

    f_stop: float = 3.0
    """N: a lift or transport reading above this is a snag (stop and swing)."""
    f_fail: float = 1.0
    """N: the load before release must be below this (about one harness's weight)."""
    swing: tuple[float, float, float] = (math.pi / 4, math.pi / 3, math.pi / 3)
    """Swing angles (theta_3, theta_4, theta_5) of the main arm's last three joints, rad."""
    omega: float = math.pi / 2
    """rad/s, the permitted joint speed of a swing."""
    repeats: int = 2
    d_f: float = 0.1
    d_theta: float = math.pi / 18
    swing_limit: tuple[float, float, float] = (math.pi / 2, math.pi / 2, math.pi)
    """The largest swing angles the joints allow."""
    flat_slope: float = 0.05
    """N/s: a lift whose filtered F_z rises slower than this loads nothing (regrasp)."""
    flat_load: float = 0.3
    """N: ... and stays below this (the author's code: intercept < 0.3)."""

    def __post_init__(self) -> None:
        if len(self.swing) != 3 or len(self.swing_limit) != 3:
            raise UntwineError("a swing has three joint angles (theta_3, theta_4, theta_5)")
        if not (0 < self.f_fail < self.f_stop):
            raise UntwineError(f"need 0 < F_fail < F_stop, got {self.f_fail}, {self.f_stop}")
        if self.omega <= 0 or self.repeats < 1 or self.d_f <= 0 or self.d_theta <= 0:
            raise UntwineError("swing speed, repeats and tuning steps must be positive")
        if any(not 0 <= a <= lim for a, lim in zip(self.swing, self.swing_limit, strict=True)):
            raise UntwineError(f"swing angles {self.swing} outside the joint limits")

    def to_dict(self) -> dict[str, Any]:
        return {
            "f_stop": float(self.f_stop),
            "f_fail": float(self.f_fail),
            "swing": [float(a) for a in self.swing],
            "omega": float(self.omega),
            "repeats": int(self.repeats),
            "d_f": float(self.d_f),
            "d_theta": float(self.d_theta),
            "swing_limit": [float(a) for a in self.swing_limit],
            "flat_slope": float(self.flat_slope),
            "flat_load": float(self.flat_load),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LoopParams:
        try:
            kw: dict[str, Any] = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
            for k in ("swing", "swing_limit"):
                if k in kw:
                    kw[k] = tuple(float(a) for a in kw[k])
            if "repeats" in kw:
                kw["repeats"] = int(kw["repeats"])
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise UntwineError(f"loop parameters have a bad value: {exc}") from None


def lift_check(
    t: np.ndarray, fz: np.ndarray, params: LoopParams, since: float | None = None
) -> tuple[str, float | None]:
    """Algorithm 3, lines 4-8, on a lift's trace: (``stop`` | ``regrasp`` | ``ok``, the time of
    the stop or None). ``stop``: a reading exceeded F_stop (the lift stops there);
    ``regrasp``: the filtered F_z stayed flat and light (dF_z/dt -> 0: the end of a long
    harness is held and the rest lies in the bin). ``since``: when the lift began, the
    readings before it being the filter's history (:func:`sensor_fz`)."""
    ts, f = sensor_fz(t, fz, since=since)
    if f.size == 0:
        return "regrasp", None
    over = np.nonzero(f > params.f_stop)[0]
    if over.size:
        return "stop", float(ts[over[0]])
    if f.size >= 2:
        slope, intercept = np.polyfit(ts - ts[0], f, 1)
    else:
        slope, intercept = 0.0, float(f[0])
    if abs(slope) < params.flat_slope and max(intercept, float(f[-1])) < params.flat_load:
        return "regrasp", None
    return "ok", None


def transport_check(
    t: np.ndarray, fz: np.ndarray, params: LoopParams, since: float | None = None
) -> tuple[str, float | None]:
    """Algorithm 3, line 12, on a transport's trace (its last readings are the load just
    before release): (``finish`` | ``retry``, the final filtered F_z); ``since`` as for
    :func:`lift_check`."""
    _, f = sensor_fz(t, fz, since=since)
    if f.size == 0:
        return "retry", None
    final = float(f[-1])
    if np.all(f <= params.f_stop) and final < params.f_fail:
        return "finish", final
    return "retry", final


class LoopDecisions(Protocol):
    """Algorithm 3's tests on a trace (times s, F_z N): what a cell asks while it runs a
    ``loop`` action."""

    def lift(
        self, t: np.ndarray, fz: np.ndarray, since: float | None = None
    ) -> tuple[str, float | None]:
        """``stop`` | ``regrasp`` | ``ok`` (and the time of a stop). ``since``: when the lift
        began; the readings before it are the sensor filter's history, not the lift's."""
        ...

    def transport(
        self, t: np.ndarray, fz: np.ndarray, since: float | None = None
    ) -> tuple[str, float | None]:
        """``finish`` | ``retry`` (and the final filtered F_z); ``since`` as for ``lift``."""
        ...


@dataclass(frozen=True)
class ThresholdDecisions:
    """The thesis's decisions (:func:`lift_check`, :func:`transport_check`) with the
    thresholds of one ``loop`` action: a :class:`LoopDecisions`."""

    params: LoopParams

    def lift(
        self, t: np.ndarray, fz: np.ndarray, since: float | None = None
    ) -> tuple[str, float | None]:
        return lift_check(t, fz, self.params, since)

    def transport(
        self, t: np.ndarray, fz: np.ndarray, since: float | None = None
    ) -> tuple[str, float | None]:
        return transport_check(t, fz, self.params, since)


def failure_label(n_transported: int) -> str | None:
    """The thesis's failure modes: A nothing transported, B several, None for one."""
    if n_transported == 0:
        return "A"
    if n_transported > 1:
        return "B"
    return None


GOAL_KINDS: tuple[str, ...] = ("pick", "pull", *HARNESS_ACTIONS, LOOP_KIND)
"""The actions that carry parts to the goal bin (a drop goes to the buffer bin)."""


@dataclass
class AttemptRecord:
    """One attempt of an episode as the episode loop records it and policies learn from it.

    An attempt is what a policy decided on one observation: one primitive
    (``action``), or a sequence of them when the policy asked for more with
    :meth:`untwine.policies.Policy.follow_up` (``follow_ups``, in order; the
    closed loop of thesis ch. 5 lifts, reads the wrist force, swings, ...).
    ``kind`` is the first action's kind, or ``None`` when the policy found no
    action; ``n_transported`` and ``moved`` sum up the whole attempt; ``grasp``
    is the perceived grasp (pixel ``u``, ``v`` of the observed bin's height
    map) the attempt started from. ``valid`` is ``False`` when the physics
    failed during the attempt: the cell went back to the state before it, and
    the metrics count it apart (``info["error"]`` says what happened).
    """

    episode: str
    index: int
    kind: str | None
    n_transported: int
    failure: str | None
    duration_s: float
    compute_s: float
    bin: str = "main"
    grasp: dict | None = None
    action: dict | None = None
    moved: list[int] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    follow_ups: list[dict] = field(default_factory=list)
    valid: bool = True

    @property
    def is_goal(self) -> bool:
        """A goal attempt (thesis 3.5.1; a *place attempt* of 4.4.2): a pick, a pull or a
        harness action; not a drop, not an attempt on which the policy found no action, and
        not one whose load force recovery put back (``info["recovered"]``, 4.4.4)."""
        return self.kind in GOAL_KINDS and not self.info.get("recovered")

    @property
    def success(self) -> bool:
        return self.is_goal and self.n_transported == 1

    @property
    def disturbed(self) -> bool:
        """The attempt changed its bin's pile: it moved a part out of the bin, lifted a
        load that force recovery put back, or dropped a load it lifted back into the bin it
        came from (the buffer bin's drops; ``info["lifted"]``); in those two ``moved`` stays
        empty. An emptying episode counts attempts without it as idle; a policy's misses
        are only the grasps of such attempts."""
        return bool(self.moved) or bool(self.info.get("recovered") or self.info.get("lifted"))

    def to_dict(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "index": self.index,
            "kind": self.kind,
            "bin": self.bin,
            "n_transported": self.n_transported,
            "failure": self.failure,
            "duration_s": self.duration_s,
            "compute_s": self.compute_s,
            "grasp": self.grasp,
            "action": self.action,
            "moved": self.moved,
            "info": self.info,
            "follow_ups": self.follow_ups,
            "valid": self.valid,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AttemptRecord:
        return cls(
            episode=d["episode"],
            index=int(d["index"]),
            kind=d.get("kind"),
            n_transported=int(d["n_transported"]),
            failure=d.get("failure"),
            duration_s=float(d["duration_s"]),
            compute_s=float(d["compute_s"]),
            bin=d.get("bin", "main"),
            grasp=d.get("grasp"),
            action=d.get("action"),
            moved=list(d.get("moved", [])),
            info=dict(d.get("info", {})),
            follow_ups=list(d.get("follow_ups", [])),
            valid=bool(d.get("valid", True)),
        )


@dataclass
class Observation:
    """A depth frame of one bin plus, where known, the per-pixel part ids (-1 background)."""

    frame: DepthFrame
    mask: np.ndarray | None = None
    bin: str = "main"
    roi: np.ndarray | None = None
    """Where grasp centres may lie (bool, the frame's shape), e.g. the bin interior."""
    floor_depth: float | None = None
    """Distance from the camera to the bin floor along its axis, when known."""

    def height_map(self) -> DepthFrame:
        """The frame as a height map above the bin floor."""
        return self.frame.height_map(floor_depth=self.floor_depth)


@runtime_checkable
class Cell(Protocol):
    """A bin-picking cell, simulated or real: what the episode loop drives.

    A real robot cell implements these with its own drivers. ``observation``
    is what a policy sees of one bin (the depth frame cropped to it, the grasp
    region, the floor depth); ``part_locations`` says where each part is (a
    real cell that cannot tell parts apart may report one entry per part it
    counts in a bin from depth).
    """

    def reset(self, parts: Any, seed: int | None = None) -> None:
        """Fill the main bin with ``parts`` (e.g. ``["u_bolt:20"]``), reproducibly by seed."""
        ...

    def observe(self, bin: str = "main") -> DepthFrame:
        """Top-down depth frame of a bin (pinhole, metres along the optical axis)."""
        ...

    def observe_full(self, bin: str = "main") -> Observation:
        """Depth frame plus the part-id mask where the cell knows it."""
        ...

    def observation(self, bin: str = "main") -> Observation:
        """What a policy sees of ``bin``: the frame cropped to it, grasp region, floor depth."""
        ...

    def part_locations(self) -> list[str]:
        """Where each part is: ``goal``, ``buffer``, ``main`` or ``outside``."""
        ...

    def execute(self, action: Action) -> Outcome:
        """Run one motion primitive and report what happened."""
        ...
