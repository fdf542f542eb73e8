"""Motion machinery the primitives share.

A motion is a sequence of :class:`Waypoint` segments: joint targets (arm x, y,
z, yaw and finger closure) interpolated over a duration and followed by the
position servos, simulated step by step. While one action runs, a
:class:`Trace` collects the wrist wrench and the modelled execution time
(simulated segments plus the unsimulated approaches).

Also here: teleporting and parking the gripper in free air, the physics
settings for holding (``gripping``), pinched parts and the optional hold
assist, waiting for released parts to land, and the geometric limits
(workspace clipping, yaw wrapping, how far a pull may go before a wall).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from untwine.sim.world import BinSpec, CellConfig

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell

FT_DECIMATION = 2  # record the wrist wrench every 2 steps (250 Hz at 2 ms)


@dataclass
class Waypoint:
    """Targets at the end of a segment: arm (x, y, z, yaw), finger closure, and duration (s)."""

    x: float
    y: float
    z: float
    yaw: float
    close: float  # finger joint target (0 open .. beyond half the max opening: squeezing)
    duration: float


@dataclass
class Trace:
    """What one action records while it runs.

    ``force``: rows of ``t, Fx, Fy, Fz, Tx, Ty, Tz`` (``t`` from ``t_start``, the
    simulated time the action began); ``modelled``: the execution time so far (s).
    """

    t_start: float
    force: list[np.ndarray] = field(default_factory=list)
    modelled: float = 0.0

    @classmethod
    def start(cls, cell: SimCell) -> Trace:
        assert cell.data is not None
        return cls(t_start=float(cell.data.time))

    def force_array(self) -> np.ndarray:
        """The recorded wrench rows as a (T, 7) float32 array."""
        return np.array(self.force, dtype=np.float32).reshape(-1, 7)


# ------------------------------------------------------------------ free-air moves
def finger_max(cfg: CellConfig) -> float:
    return 0.5 * cfg.gripper.model.max_opening - 0.0005


SHUT_WITHIN = 0.0005
"""m: jaws whose fingers both close to within this of their stop hold nothing (a
1 mm-radius cable between the pads keeps each finger 1 mm off it)."""


def jaws_shut(cell: SimCell) -> bool:
    """Whether both fingers have closed onto their stops: the gripper holds nothing, as a
    real gripper's finger position tells."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    stop = finger_max(cell.cfg)
    return all(float(d.qpos[q]) > stop - SHUT_WITHIN for q in idx.finger_qpos)


def set_arm(cell: SimCell, q: Sequence[float], close: float) -> None:
    """Teleport the gripper (free air only) to (x, y, z, yaw) ``q`` and hold it there (a
    wrist's J3, J4 straight: the fingertips at (x, y, z))."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    for k in range(4):
        d.qpos[idx.arm_qpos[k]] = q[k]
        d.qvel[idx.arm_dofs[k]] = 0.0
        d.ctrl[idx.arm_act[k]] = q[k]
    for qa, da, aa in zip(idx.wrist_qpos, idx.wrist_dofs, idx.wrist_act, strict=True):
        d.qpos[qa], d.qvel[da], d.ctrl[aa] = 0.0, 0.0, 0.0
    for k in range(2):
        d.qpos[idx.finger_qpos[k]] = min(close, finger_max(cell.cfg))
        d.qvel[idx.finger_dofs[k]] = 0.0
        d.ctrl[idx.finger_act[k]] = close


def park_gripper(cell: SimCell) -> None:
    """Teleport the open gripper to its home pose."""
    hx, hy, hz = cell.cfg.gripper.home
    set_arm(cell, (hx, hy, hz, 0.0), 0.0)
    park_support(cell)


def park_support(cell: SimCell) -> None:
    """Teleport the support arm (if the cell has one) open to its park pose."""
    d, idx, sup = cell.data, cell.idx, cell.cfg.support
    assert d is not None and idx is not None
    if idx.support is None or sup is None:
        return
    s = idx.support
    for qa, da, aa, v in zip(s.qpos, s.dofs, s.act, (*sup.park, 0.0), strict=True):
        d.qpos[qa], d.qvel[da], d.ctrl[aa] = v, 0.0, v
    for qa, da, aa in zip(s.finger_qpos, s.finger_dofs, s.finger_act, strict=True):
        d.qpos[qa], d.qvel[da], d.ctrl[aa] = 0.0, 0.0, 0.0


def approach_time(cfg: CellConfig, x: float, y: float, z: float, yaw: float) -> float:
    """Modelled time of the unsimulated move from home to (x, y, z, yaw)."""
    gr = cfg.gripper
    hx, hy, hz = gr.home
    return max(
        math.hypot(x - hx, y - hy) / gr.speed, abs(z - hz) / gr.vspeed, abs(yaw) / gr.yaw_speed
    )


# ---------------------------------------------------------------- simulated moves
def targets(cell: SimCell) -> np.ndarray:
    """The arm's current joint targets: x, y, z, yaw, finger closure."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    return np.array([d.ctrl[a] for a in idx.arm_act] + [d.ctrl[idx.finger_act[0]]])


def record(cell: SimCell, trace: Trace) -> None:
    """Append the current wrist wrench to ``trace``."""
    assert cell.data is not None
    trace.force.append(np.concatenate([[cell.data.time - trace.t_start], cell.wrench()]))


def run_segment(
    cell: SimCell,
    trace: Trace,
    wp: Waypoint,
    wiggle: tuple[float, int] | None = None,
    smooth: bool = True,
    until: Callable[[], bool] | None = None,
) -> bool:
    """Interpolate joint targets from the current ones to ``wp`` over its duration.

    ``wiggle`` = (amplitude in rad, half-periods) adds a yaw oscillation on the way.
    ``smooth``: a cosine profile (start and stop at rest); otherwise linear, for a chain
    of segments along a path (the helix). ``until``: checked whenever the wrench is
    recorded; when it holds the segment stops there (the targets stay where they were) and
    True is returned (the modelled time counts only the part run).
    """
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    start = targets(cell)
    x, y, z = clip_to_workspace(cell.cfg, wp.x, wp.y, wp.z)
    goal = np.array([x, y, z, wp.yaw, wp.close])
    n = max(1, int(round(wp.duration / m.opt.timestep)))
    for k in range(1, n + 1):
        s = k / n
        # smooth start and stop (cosine profile): a velocity step shakes parts loose
        f = (0.5 - 0.5 * math.cos(math.pi * s)) if smooth else s
        q = start + (goal - start) * f
        if wiggle is not None:
            amp, count = wiggle
            q[3] += amp * math.sin(math.pi * count * s)
        for j in range(4):
            d.ctrl[idx.arm_act[j]] = q[j]
        d.ctrl[idx.finger_act[0]] = q[4]
        d.ctrl[idx.finger_act[1]] = q[4]
        cell.step(1)
        if k % FT_DECIMATION == 0:
            record(cell, trace)
            if until is not None and until():
                trace.modelled += wp.duration * k / n
                return True
    trace.modelled += wp.duration
    return False


def hold(cell: SimCell, trace: Trace, duration: float) -> None:
    """Keep the current targets for ``duration`` seconds."""
    t = targets(cell)
    run_segment(cell, trace, Waypoint(t[0], t[1], t[2], t[3], t[4], duration))


LANDED_CALM = 0.2
"""s every rigid part must stay slower than the cell's ``settle_speed`` before a released
load counts as landed (as a settled pile does: ``SimCell.settle``)."""
RIGID_LANDING_S = 2.0
"""s a released load of rigid parts may take to come to rest."""


def wait_landed(
    cell: SimCell, trace: Trace, max_time: float, speed: float = 0.05, calm: float = 0.0
) -> None:
    """Let released parts fall and come to rest (up to ``max_time``): every part slower than
    ``speed`` (m/s) for ``calm`` seconds (0: at one check). The next observation sees the
    bin as it is then, so a rigid load waits until it lies still (``landed``); until
    2026-12-25 it waited until every part was slower than 5 cm/s once, and parts went on
    sliding after it, a median 1-4 mm and up to 42 mm in the next second on the empty
    task, under grasps planned on the image taken before (A failures in the buffer bin).
    Cables creep, so harness loads keep that rule."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    lin = idx.part_linear_dofs()
    dt = float(m.opt.timestep)
    t0 = d.time
    steps = 0
    still = 0.0
    while d.time - t0 < max_time:
        cell.step(1)
        steps += 1
        if steps % FT_DECIMATION == 0:
            record(cell, trace)
        if steps >= 100 and steps % 10 == 0:
            still = still + 10 * dt if np.abs(d.qvel[lin]).max() < speed else 0.0
            if still >= calm:
                break
    trace.modelled += float(d.time - t0)


def landed(cell: SimCell, trace: Trace) -> None:
    """:func:`wait_landed` for a load of rigid parts: still below the cell's settle speed
    for :data:`LANDED_CALM`, up to :data:`RIGID_LANDING_S`."""
    wait_landed(cell, trace, RIGID_LANDING_S, cell.cfg.settle_speed, LANDED_CALM)


# --------------------------------------------------------------------- holding
@contextlib.contextmanager
def gripping(cell: SimCell) -> Iterator[None]:
    """Physics settings for while the jaws hold something (noslip sweeps, impratio), then
    restore."""
    m = cell.model
    assert m is not None
    gr = cell.cfg.gripper
    before = int(m.opt.noslip_iterations)
    impratio = float(m.opt.impratio)
    m.opt.noslip_iterations = max(before, gr.hold_noslip_iterations)
    if gr.hold_impratio is not None:
        m.opt.impratio = gr.hold_impratio
    try:
        yield
    finally:
        m.opt.noslip_iterations = before
        m.opt.impratio = impratio


def pinched_parts(cell: SimCell) -> list[int]:
    """Parts touched by both finger pads right now."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    touch: list[set[int]] = [set(), set()]
    if d.ncon:
        geom = d.contact.geom[: d.ncon]
        parts = idx.contact_parts(geom, d.contact.flex[: d.ncon])
        for k, pad in enumerate(idx.pads):
            for side in (0, 1):
                hit = (geom[:, side] == pad) & (parts[:, 1 - side] >= 0)
                touch[k].update(int(p) for p in parts[hit, 1 - side])
    return sorted(touch[0] & touch[1])


def engage_hold(cell: SimCell, i: int) -> None:
    """Weld part ``i`` to the hand in its current relative pose (the hold assist)."""
    idx = cell.idx
    assert idx is not None
    _weld_to_hand(cell, idx.holds[i], idx.part_bodies[i])


def release_holds(cell: SimCell) -> None:
    """Let go of every hold-assist weld and pinch tie (the jaws open)."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    for eq in idx.holds:
        if eq >= 0:
            d.eq_active[eq] = 0
    for eq in idx.pinches:
        d.eq_active[eq] = 0
    if idx.pinch_weld >= 0:
        d.eq_active[idx.pinch_weld] = 0
    cell.pinch_ties.clear()


PALM_HEIGHT = 0.02
"""m from the wrist flange (the hand body's origin) down to the top of the finger pads."""


def _axis_distance(a: np.ndarray, b: np.ndarray, z_lo: float, z_hi: float) -> float:
    """Distance from the segment a-b (hand frame) to the jaws' centre line x = y = 0 between
    heights z_lo and z_hi (sampled along the segment)."""
    t = np.linspace(0.0, 1.0, 9)[:, None]
    p = a + (b - a) * t
    dz = np.maximum(np.maximum(z_lo - p[:, 2], p[:, 2] - z_hi), 0.0)
    return float(np.min(np.hypot(np.hypot(p[:, 0], p[:, 1]), dz)))


def engage_pinch(cell: SimCell, parts: Sequence[int]) -> list[int]:
    """Tie the cable edge between the pads of each pinched harness in ``parts`` to the hand
    (``GripperSpec.pinch``); returns the harnesses tied."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    gr = cell.cfg.gripper
    if not idx.pinches:
        return []
    h = idx.hand_body
    R = d.xmat[h].reshape(3, 3)
    z_lo, z_hi = -(PALM_HEIGHT + gr.finger_length), -PALM_HEIGHT
    cell.pinch_slipped.clear()
    slots = [eq for eq in idx.pinches if not d.eq_active[eq]]
    tied: list[int] = []
    rigid, cables = _face_pinches(cell)
    for i in parts:
        hi = idx.harnesses.get(i)
        if hi is None or len(slots) < 2:
            continue
        box = [int(b) for b in hi.rigid_bodies if int(b) in rigid]
        if box and idx.pinch_weld >= 0 and not d.eq_active[idx.pinch_weld]:
            _weld_to_hand(cell, idx.pinch_weld, box[0])  # a connector (or junction) in the jaws
            cell.pinch_ties[idx.pinch_weld] = i
            tied.append(i)
            continue
        if i not in cables:  # no cable of it between the pads' faces
            continue
        best: tuple[float, int, int, np.ndarray, np.ndarray] | None = None
        for bodies in hi.cable_bodies:
            P = (d.xpos[bodies] - d.xpos[h]) @ R  # vertices in the hand frame
            for e in range(len(bodies) - 1):
                dist = _axis_distance(P[e], P[e + 1], z_lo, z_hi)
                if best is None or dist < best[0]:
                    best = (dist, int(bodies[e]), int(bodies[e + 1]), P[e], P[e + 1])
        if best is None or best[0] > 0.5 * gr.model.finger_width + 2.0 * hi.spec.radius:
            continue
        for body, local in ((best[1], best[3]), (best[2], best[4])):
            eq = slots.pop(0)
            m.eq_obj2id[eq] = body
            m.eq_data[eq, :] = 0.0
            m.eq_data[eq, 0:3] = local  # on the hand (body 1); the vertex itself on body 2
            d.eq_active[eq] = 1
            cell.pinch_ties[eq] = i
        tied.append(i)
    return tied


FACE_NORMAL = 0.7
"""A pad contact is on the pad's inner face when its normal is within 45 degrees of the
closing axis (a pad resting on top of a cable or connector does not pinch it)."""


def _face_pinches(cell: SimCell) -> tuple[set[int], set[int]]:
    """What both finger pads touch with their inner faces right now: (rigid bodies, harness
    parts by their cables)."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    axis = d.xmat[idx.hand_body].reshape(3, 3)[:, 0]
    bodies: list[set[int]] = [set(), set()]
    cables: list[set[int]] = [set(), set()]
    for k in range(d.ncon):
        c = d.contact[k]
        g = (int(c.geom[0]), int(c.geom[1]))
        for pad in (0, 1):
            if idx.pads[pad] not in g:
                continue
            if abs(float(np.dot(c.frame[:3], axis))) < FACE_NORMAL:
                continue
            side = 1 if g[0] == idx.pads[pad] else 0  # the other object's side
            if c.flex[side] >= 0:
                part = int(idx.flex_part[int(c.flex[side])])
                if part >= 0:
                    cables[pad].add(part)
            elif g[side] >= 0:
                bodies[pad].add(int(m.geom_bodyid[g[side]]))
    return bodies[0] & bodies[1], cables[0] & cables[1]


def _weld_to_hand(cell: SimCell, eq: int, body: int) -> None:
    """Weld ``body`` to the hand where it is now (equality ``eq``, the hand its body 1)."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    h = idx.hand_body
    R1 = d.xmat[h].reshape(3, 3)
    q1i = np.zeros(4)
    mujoco.mju_negQuat(q1i, d.xquat[h])
    rq = np.zeros(4)
    mujoco.mju_mulQuat(rq, q1i, d.xquat[body])
    m.eq_obj2id[eq] = body
    m.eq_data[eq, :] = 0.0
    m.eq_data[eq, 3:6] = R1.T @ (d.xpos[body] - d.xpos[h])
    m.eq_data[eq, 6:10] = rq
    m.eq_data[eq, 10] = 1.0
    d.eq_active[eq] = 1


def pinch_slips(cell: SimCell) -> list[int]:
    """Release the ties of every harness whose load along the pads' plane exceeds their
    friction limit (``2 pad_friction grip_force``); returns the harnesses that slipped.
    The cell calls this after every step while a tie holds."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    gr = cell.cfg.gripper
    n = d.nefc
    rows = np.flatnonzero(d.efc_type[:n] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    load: dict[int, np.ndarray] = {}
    for eq, i in cell.pinch_ties.items():
        r = rows[d.efc_id[rows] == eq]
        if len(r) >= 3:  # a tie's 3 rows, or a weld's 6 (force first, then torque)
            load[i] = load.get(i, np.zeros(3)) + d.efc_force[r[:3]]
    R = d.xmat[idx.hand_body].reshape(3, 3)
    limit = 2.0 * gr.pad_friction * gr.grip_force
    slipped = []
    for i, f in load.items():
        fh = R.T @ f  # hand frame: x is the closing axis, the mechanism takes it
        if math.hypot(fh[1], fh[2]) > limit:
            slipped.append(i)
    for eq in [eq for eq, i in cell.pinch_ties.items() if i in slipped]:
        d.eq_active[eq] = 0
        del cell.pinch_ties[eq]
    return slipped


# ------------------------------------------------------------------- geometry
def wrap_yaw(yaw: float) -> float:
    """Parallel jaws are symmetric under a half turn: bring yaw into (-pi/2, pi/2]."""
    y = math.fmod(yaw, math.pi)
    if y > math.pi / 2:
        y -= math.pi
    elif y <= -math.pi / 2:
        y += math.pi
    return y


def clip_to_workspace(cfg: CellConfig, x: float, y: float, z: float) -> tuple[float, float, float]:
    (x0, x1), (y0, y1), (z0, z1) = cfg.gripper.workspace
    return (min(max(x, x0), x1), min(max(y, y0), y1), min(max(z, z0), z1))


def pull_limit(
    cfg: CellConfig, b: BinSpec, x: float, y: float, yaw: float, dx: float, dy: float, dist: float
) -> float:
    """Shorten a pull so the gripper stops before the bin wall."""
    gm = cfg.gripper.model
    # half extents of the gripper footprint in world x and y
    hx = 0.5 * gm.footprint * abs(math.cos(yaw)) + 0.5 * gm.finger_width * abs(math.sin(yaw))
    hy = 0.5 * gm.footprint * abs(math.sin(yaw)) + 0.5 * gm.finger_width * abs(math.cos(yaw))
    margin = 0.005
    lim = dist
    for c, h, p, dd, ext in (
        (b.center[0], 0.5 * b.inner[0], x, dx, hx),
        (b.center[1], 0.5 * b.inner[1], y, dy, hy),
    ):
        if abs(dd) < 1e-9:
            continue
        wall = c + math.copysign(h - margin - ext, dd)
        lim = min(lim, max((wall - p) / dd, 0.0))
    return float(max(lim, 0.0))
