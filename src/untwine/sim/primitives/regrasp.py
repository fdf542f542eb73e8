"""The regrasp primitive of thesis 5.2.1: hand the held harness to the support arm and take
it back nearer its middle, by force feedback alone (no camera).

From a closed grasp (the harness held near its end, hanging below the main gripper):

1. the main arm carries it to a fixed pose (``Regrasp.pose``: fingertips at (x, y, z), the
   wrist straight, yaw pi/2, the cable between the pads running along world x) and lets
   it hang still;
2. it spins its wrist by pi and back, reading the wrist torque in both poses: the long
   part of the cable leaves the jaws on one side, its weight twists the wrist about world
   y; the pose with the smaller torque about world y (the long part towards +x, the
   support arm's side) is kept;
3. the support arm (parked at +x, its jaws pointing at -x and closing along y) comes in
   ``below_main`` under the main fingertips, its jaws spanning the side where the cable
   leaves the main pads (``past``), closes them to a cage around the cable (``cage``),
   slides ``slide`` further down along it and closes on it; when its fingers close on
   nothing it sweeps in again at that depth from ``reach`` out (a stiff cable held
   sideways hangs at a slant), then deeper along -x (``search``); when that side holds
   nothing the main arm turns to the other pose and the support searches there
   (``both_sides``: the torque of a curled harness's whole weight can point away from
   where its cable leaves the jaws);
4. the main gripper opens and backs off to -x; the support pulls the cable up by
   ``pull``;
5. the main arm turns its wrist sideways (theta_4 = -pi/2, yaw pi/2: jaws pointing at +x,
   closing along y), comes in ``below_support`` under the support's jaws and grasps there
   (its pinch ties engage as in a pick);
6. the support opens, backs off and returns to its park pose; the main arm straightens its
   wrist, the load hanging from the new grasp.

The thesis gives three offsets, 0.03, 0.08 and 0.15 m (the author's plugin); here they are
``below_main``, ``below_support`` and ``slide``/``pull``. The new grasp lies about
``below_main + slide + below_support`` along the cable from the old one when the cable hangs
straight; a cable that does not hang below the jaws (curled, swinging) makes the support
miss it: the thesis's failure mode C, reported as ``info["regrasp"]["ok"] = False``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from untwine.errors import UntwineError
from untwine.sim.arm import main_carriage_for
from untwine.sim.harness_model import vertex_positions
from untwine.sim.primitives import joints
from untwine.sim.primitives.joints import (
    hold_still,
    main_targets,
    move_main,
    move_support,
    support_targets,
)
from untwine.sim.primitives.motion import (
    PALM_HEIGHT,
    Trace,
    engage_pinch,
    park_support,
    pinched_parts,
    release_holds,
)

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


@dataclass(frozen=True)
class Regrasp:
    """Regrasp parameters (m, s): see the module docstring."""

    pose: tuple[float, float, float] = (0.10, 0.0, 1.5)
    below_main: float = 0.03
    slide: float = 0.15
    pull: float = 0.15
    below_support: float = 0.08
    settle: float = 1.5
    """s the load hangs still before each torque reading (the mean of its last third)."""
    search: tuple[float, ...] = (0.0, -0.045, -0.09)
    """m along x of each try of a gripper (the next after one that closed on nothing, as
    its finger positions tell): the support's fingertips this far along -x from where
    ``past`` puts them, the main arm's along +x from below the support's palm; each
    sweeps in again (its palm pushes a cable in its way into the jaws)."""
    approach: float = 0.12
    """m off the cable's line where each gripper turns and waits (the main arm's
    sideways carriage sits 0.12 m further back: within its x range from ``pose``)."""
    past: float = -0.015
    """m past the main fingertips' vertical line (towards -x) where the support's fingertips
    stop below the main jaws: at -0.015 its jaws span 1.5-6 cm out on the +x side, where
    a stiff cable held along x leaves the main pads and bends down (4-6 cm out at
    ``below_main`` for harness_120; with the fingertips 2 cm inside the line it lay at the
    support's palm and slid out past it)."""
    reach: float = 0.30
    """m past the main fingertips' line (+x) where the support starts each search sweep at
    the slide's depth: a stiff cable leaving the jaws sideways hangs at a slant, up to
    about 0.15 m out there (harness_120)."""
    cage: float | None = 0.006
    """m wider than the thickest cable's diameter the support's jaws stand while they
    slide down along it (the thesis: the support "moves downward and ensures the object is
    securely held in the gripper"); None: wide open."""
    both_sides: bool = True
    """When the support finds nothing on the side the torques chose, turn the main wrist to
    the other pose and search there too (the torque of a curled harness's whole weight
    can point the other way from where its cable leaves the jaws)."""

    def __post_init__(self) -> None:
        for name in ("below_main", "slide", "pull", "below_support", "settle", "approach", "reach"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and 0.0 <= v <= 3.0):
                raise UntwineError(f"regrasp {name} must lie in 0..3 (m or s), got {v}")
        if self.below_main < 0.02 or self.below_support < 0.02:
            raise UntwineError("the two grippers need at least 2 cm between their jaws")
        if not (math.isfinite(self.past) and -0.045 <= self.past <= 0.5):
            raise UntwineError(f"regrasp past must lie in -0.045..0.5 m, got {self.past}")
        if self.cage is not None and not (math.isfinite(self.cage) and 0.0 <= self.cage <= 0.03):
            raise UntwineError(f"regrasp cage must be None or lie in 0..0.03 m, got {self.cage}")
        if not self.search:
            raise UntwineError("regrasp search needs at least one try")


def _squeeze(cell: SimCell) -> float:
    return 0.5 * cell.cfg.gripper.model.max_opening + 0.02


def _set_main_fingers(cell: SimCell, close: float) -> None:
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    for a in idx.finger_act:
        d.ctrl[a] = close


def _set_support_fingers(cell: SimCell, close: float) -> None:
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None and idx.support is not None
    for a in idx.support.finger_act:
        d.ctrl[a] = close


def support_pinched(cell: SimCell) -> list[int]:
    """Parts touched by both of the support's pads right now."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None and idx.support is not None
    touch: list[set[int]] = [set(), set()]
    if d.ncon:
        geom = d.contact.geom[: d.ncon]
        parts = idx.contact_parts(geom, d.contact.flex[: d.ncon])
        for k, pad in enumerate(idx.support.pads):
            for side in (0, 1):
                hit = (geom[:, side] == pad) & (parts[:, 1 - side] >= 0)
                touch[k].update(int(p) for p in parts[hit, 1 - side])
    return sorted(touch[0] & touch[1])


def tie_support(cell: SimCell, held: Sequence[int]) -> list[int]:
    """Tie the cable edge of the first harness of ``held`` nearest the support jaws' centre
    line to the support hand (its two ``sup_pinch`` connects hold one edge), as the main
    gripper's pinch ties do; returns ``[i]`` of the harness tied, ``[]`` when nothing is held
    or none of its edges lies between the pads. No slip model: in a regrasp the support
    carries the harness's weight, a tenth of what its pads hold by friction (2 x 1.0 x
    10 N)."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None and idx.support is not None
    s, gr = idx.support, cell.cfg.gripper
    if not held or not s.pinches:
        return []
    i = int(held[0])
    hi = idx.harnesses.get(i)
    if hi is None:
        return []
    h = s.hand_body
    R = d.xmat[h].reshape(3, 3)
    z_lo, z_hi = -(PALM_HEIGHT + gr.finger_length), -PALM_HEIGHT
    best: tuple[float, int, int, np.ndarray, np.ndarray] | None = None
    u = np.linspace(0.0, 1.0, 9)[:, None]
    for bodies in hi.cable_bodies:
        P = (d.xpos[bodies] - d.xpos[h]) @ R  # vertices in the support hand's frame
        for e in range(len(bodies) - 1):
            q = P[e] + (P[e + 1] - P[e]) * u
            dz = np.maximum(np.maximum(z_lo - q[:, 2], q[:, 2] - z_hi), 0.0)
            dist = float(np.min(np.hypot(np.hypot(q[:, 0], q[:, 1]), dz)))
            if best is None or dist < best[0]:
                best = (dist, int(bodies[e]), int(bodies[e + 1]), P[e], P[e + 1])
    if best is None or best[0] > 0.5 * gr.model.finger_width + 2.0 * hi.spec.radius:
        return []
    for eq, body, local in zip(s.pinches, best[1:3], best[3:5], strict=True):
        m.eq_obj2id[eq] = body
        m.eq_data[eq, :] = 0.0
        m.eq_data[eq, 0:3] = local
        d.eq_active[eq] = 1
    return [i]


def untie_support(cell: SimCell) -> None:
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None and idx.support is not None
    for eq in idx.support.pinches:
        d.eq_active[eq] = 0


def world_torque(cell: SimCell, trace: Trace, duration: float) -> np.ndarray:
    """Hold still ``duration`` s and return the mean wrist torque (world frame, N m) and
    F_z over its last third: (Tx, Ty, Tz, Fz)."""
    d, m = cell.data, cell.model
    assert d is not None and m is not None
    n0 = len(trace.force)
    hold_still(cell, trace, duration)
    rows = trace.force_array()[n0:]
    rows = rows[2 * len(rows) // 3 :]
    site = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft_site"))
    R = d.site_xmat[site].reshape(3, 3)
    t = R @ rows[:, 4:7].mean(axis=0).astype(np.float64)
    return np.array([*t, float(rows[:, 3].mean())])


def regrasp(cell: SimCell, trace: Trace, spec: Regrasp | None = None) -> dict:
    """Regrasp the harness the main gripper holds (run with the jaws closed, inside
    ``cell.gripping()``); returns ``{"regrasp": {...}}`` for ``Outcome.info``."""
    spec = spec or Regrasp()
    d, idx, gr = cell.data, cell.idx, cell.cfg.gripper
    assert d is not None and idx is not None
    if gr.wrist is None or idx.support is None:
        raise UntwineError("regrasping needs the harness cell's wrist and support arm")
    pivot = gr.wrist.pivot
    squeeze = _squeeze(cell)
    x_r, y_r, z_r = spec.pose
    info: dict = {"pose": list(spec.pose)}
    held = pinched_parts(cell)
    info["held_before"] = held

    # 1-2. the fixed pose, the spin and the torques
    yaw_a = math.pi / 2
    move_main(cell, trace, [x_r, y_r, z_r, 0.0, 0.0, yaw_a])
    ta = world_torque(cell, trace, spec.settle)
    move_main(cell, trace, [x_r, y_r, z_r, 0.0, 0.0, yaw_a - math.pi])
    tb = world_torque(cell, trace, spec.settle)
    keep_a = ta[1] <= tb[1]
    info["torque_y"] = [float(ta[1]), float(tb[1])]
    info["fz"] = float(0.5 * (ta[3] + tb[3]))
    if keep_a:
        move_main(cell, trace, [x_r, y_r, z_r, 0.0, 0.0, yaw_a])
        hold_still(cell, trace, spec.settle)
    yaw = yaw_a if keep_a else yaw_a - math.pi
    if held:  # the simulator's truth, to check the decision: where the long part leaves
        info["long_dx"] = _long_side(cell, held[0])

    # 3. the support comes in below the main jaws, slides down, closes; when its fingers
    # close on nothing it sweeps in again from farther out, then deeper along -x; when it
    # finds nothing on that side, the main arm turns to the other pose and it tries there
    sup_yaw = 0.0
    tries, sides = 0, 0
    other = yaw_a - math.pi if keep_a else yaw_a
    for side in (yaw, other)[: 2 if spec.both_sides else 1]:
        if sides:
            _retreat_support(cell, trace, spec)
            move_main(cell, trace, [x_r, y_r, z_r, 0.0, 0.0, side])
            load = world_torque(cell, trace, spec.settle)[3]
            if load < 0.5 * info["fz"] or _closed_on_nothing(cell, idx.finger_qpos):
                break  # the load is gone (wrist) or never was (fingers): nothing to hand over
        sides += 1
        yaw = side
        found, x_s, z_s, n = _support_search(cell, trace, spec)
        tries += n
        if found:
            break
    info["support_sides"] = sides
    info["support_tries"] = tries
    info["support_held"] = support_pinched(cell)
    info["support_tied"] = tie_support(cell, info["support_held"])
    if not info["support_held"]:  # the main arm keeps the harness (failure mode C)
        _set_support_fingers(cell, 0.0)
        hold_still(cell, trace, 0.3)
        _retreat_support(cell, trace, spec)
        move_main(cell, trace, [x_r, y_r, z_r, 0.0, 0.0, yaw])
        return _done(cell, trace, spec, info, held)

    # 4. the main gripper lets go and backs off; the support pulls up
    release_holds(cell)
    _set_main_fingers(cell, 0.0)
    hold_still(cell, trace, 0.3)
    q = main_targets(cell)
    move_main(cell, trace, [q[0] - spec.approach, q[1], q[2] + 0.03, 0.0, 0.0, yaw])
    z_s += spec.pull
    move_support(cell, trace, [x_s, y_r, z_s, sup_yaw])
    hold_still(cell, trace, 0.5)

    # 5. the main arm turns its jaws sideways and grasps below the support, feeling
    # farther along +x when its fingers close on nothing (its palm sweeping the way)
    t4, t5 = -math.pi / 2, math.pi / 2
    z_m = z_s - spec.below_support
    x_m = x_s + gr.finger_length + 0.005  # past the support's palm
    tries = 0
    for k, dx in enumerate(spec.search):
        # the sideways carriage sits a pivot behind the fingertips: keep it in its range
        x_lo = joints.main_limits(cell)[0].lower + pivot + 1e-3
        tip_wait = [max(min(x_m, x_m - dx) - spec.approach, x_lo), y_r, z_m]
        tip_grasp = [x_m - dx, y_r, z_m]
        if k:
            _set_main_fingers(cell, 0.0)
            hold_still(cell, trace, 0.3)
        move_main(cell, trace, [*main_carriage_for(tip_wait, 0.0, t4, pivot), 0.0, t4, t5])
        move_main(cell, trace, [*main_carriage_for(tip_grasp, 0.0, t4, pivot), 0.0, t4, t5])
        tries += 1
        _set_main_fingers(cell, squeeze)
        hold_still(cell, trace, gr.close_time + 0.1)
        if not _closed_on_nothing(cell, idx.finger_qpos):
            break
    info["main_tries"] = tries
    main_held = pinched_parts(cell)
    info["main_held"] = main_held
    if gr.pinch:
        info["pinch_tied"] = engage_pinch(cell, main_held)

    # 6. the support lets go and goes home (if the main arm missed, the harness falls
    # back into the bin below); the main arm straightens its wrist
    untie_support(cell)
    _set_support_fingers(cell, 0.0)
    hold_still(cell, trace, 0.3)
    _retreat_support(cell, trace, spec)
    tip = np.array(tip_grasp)
    lim = joints.main_limits(cell)[0]  # straight, the carriage sits over the fingertips
    x_up = float(np.clip(tip[0], lim.lower, lim.upper))
    move_main(cell, trace, [x_up, tip[1], tip[2] + 0.05, 0.0, 0.0, t5])
    return _done(cell, trace, spec, info, held)


def _support_search(cell: SimCell, trace: Trace, spec: Regrasp) -> tuple[bool, float, float, int]:
    """Step 3 from the park pose: the support's fingertips come in ``spec.past`` past the
    main fingertips' vertical line ``spec.below_main`` under them, the jaws cage the cable
    and slide ``spec.slide`` down it, and close; each further try of ``spec.search`` backs
    out to ``spec.reach`` past the line and sweeps in again at that depth (its palm pushing
    a slanting cable into the jaws). Returns (closed on something, fingertip x, z, tries)."""
    idx, gr = cell.idx, cell.cfg.gripper
    assert idx is not None and idx.support is not None
    x_r, y_r, z_r = spec.pose
    sup_yaw = 0.0
    z_s = z_r - spec.below_main
    xs = [x_r - spec.past + dx for dx in spec.search]  # each try's fingertip x
    _teleport_support(cell, trace, [xs[0] + spec.approach, y_r, z_s, sup_yaw])
    move_support(cell, trace, [xs[0], y_r, z_s, sup_yaw], close=0.0)
    cage = _cage(cell, spec)
    if cage:
        _set_support_fingers(cell, cage)
        hold_still(cell, trace, gr.close_time)
    z_s -= spec.slide
    move_support(cell, trace, [xs[0], y_r, z_s, sup_yaw], close=cage)
    for k, x_s in enumerate(xs):
        if k:
            s_now = support_targets(cell)
            far = max(s_now[0] + spec.approach, x_r + spec.reach)
            move_support(cell, trace, [far, y_r, z_s, sup_yaw], close=0.0)
            move_support(cell, trace, [x_s, y_r, z_s, sup_yaw], close=0.0)
        _set_support_fingers(cell, _squeeze(cell))
        hold_still(cell, trace, gr.close_time + 0.1)
        if not _closed_on_nothing(cell, idx.support.finger_qpos):
            return True, x_s, z_s, k + 1
        _set_support_fingers(cell, 0.0)
        hold_still(cell, trace, 0.3)
    return False, xs[-1], z_s, len(xs)


def _cage(cell: SimCell, spec: Regrasp) -> float:
    """Finger travel (each, m) that leaves the support's jaws ``spec.cage`` wider than the
    thickest cable; 0.0 (open) without a cage."""
    idx = cell.idx
    assert idx is not None
    if spec.cage is None:
        return 0.0
    radius = max((h.spec.radius for h in idx.harnesses.values()), default=0.005)
    gap = 2.0 * radius + spec.cage
    return max(0.0, 0.5 * (cell.cfg.gripper.model.max_opening - gap))


def _closed_on_nothing(cell: SimCell, finger_qpos: list[int]) -> bool:
    """Whether a gripper's fingers closed to less than a cable radius apart (what a real
    gripper knows from its finger positions)."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    gap = cell.cfg.gripper.model.max_opening - float(d.qpos[finger_qpos].sum())
    radius = min((h.spec.radius for h in idx.harnesses.values()), default=0.002)
    return gap < radius


def _retreat_support(cell: SimCell, trace: Trace, spec: Regrasp) -> None:
    """Back the open support off along +x and park it (nothing when it is parked)."""
    sup = cell.cfg.support
    assert sup is not None
    s = support_targets(cell)
    if np.allclose(s, [*sup.park, 0.0]):
        return
    move_support(cell, trace, [s[0] + spec.approach, s[1], s[2], s[3]], close=0.0)
    _park_support_timed(cell, trace)


def _done(cell: SimCell, trace: Trace, spec: Regrasp, info: dict, held: list[int]) -> dict:
    t_end = world_torque(cell, trace, spec.settle)
    info["fz_after"] = float(t_end[3])
    info["held_after"] = pinched_parts(cell)
    info["ok"] = bool(held and set(held) <= set(info["held_after"]) and "main_held" in info)
    return {"regrasp": info}


def _teleport_support(cell: SimCell, trace: Trace, q: list[float]) -> None:
    """Move the open support arm from its park pose to ``q`` in free air (not simulated,
    timed at its speed limits)."""
    d, idx, sup = cell.data, cell.idx, cell.cfg.support
    assert d is not None and idx is not None and idx.support is not None and sup is not None
    s = idx.support
    start = np.array([*sup.park, 0.0])
    for qa, da, aa, v in zip(s.qpos, s.dofs, s.act, q, strict=True):
        d.qpos[qa], d.qvel[da], d.ctrl[aa] = v, 0.0, v
    for qa, da, aa in zip(s.finger_qpos, s.finger_dofs, s.finger_act, strict=True):
        d.qpos[qa], d.qvel[da], d.ctrl[aa] = 0.0, 0.0, 0.0
    trace.modelled += _free_time(cell, start, np.asarray(q))


def _park_support_timed(cell: SimCell, trace: Trace) -> None:
    sup = cell.cfg.support
    assert sup is not None
    here = support_targets(cell)
    park_support(cell)
    trace.modelled += _free_time(cell, here, np.array([*sup.park, 0.0]))


def _free_time(cell: SimCell, a: np.ndarray, b: np.ndarray) -> float:
    sup = cell.cfg.support
    assert sup is not None
    lims = sup.limits()
    return max(abs(float(v1 - v0)) / lim.speed for v0, v1, lim in zip(a, b, lims, strict=True))


def _long_side(cell: SimCell, i: int) -> float:
    """x (world, m, from the fingertips) of the first 9 cm of harness ``i``'s longer part
    beyond the main grasp (on the cable it is held by)."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    tip = d.site_xpos[int(mujoco.mj_name2id(cell.model, mujoco.mjtObj.mjOBJ_SITE, "tool"))]
    g = grasp_on_cable(cell, i)
    v = vertex_positions(d, idx.harnesses[i])[g["cable"]]
    L = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(v, axis=0), axis=1))]
    spec = idx.harnesses[i].spec
    rest = spec.trunk if g["cable"] == 0 else spec.branches[g["cable"] - 1].length
    s = g["s"] * L[-1] / rest  # back from rest lengths to this cable's own
    far = L[-1] - s > s  # the longer part lies towards the cable's end
    ahead = (L - s) if far else (s - L)  # m along the longer part from the grasp
    near = (ahead > 0.0) & (ahead <= 0.09)
    return float(v[near, 0].mean() - tip[0]) if near.any() else 0.0


def grasp_on_cable(cell: SimCell, i: int) -> dict:
    """Where the main fingertips hold harness ``i``: the nearest cable point's cable (0 the
    trunk, k the k-th branch), its arc length ``s`` from that cable's start (m), and
    ``to_middle``: the distance along the cables from it to the middle of the trunk."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    tip = d.site_xpos[int(mujoco.mj_name2id(cell.model, mujoco.mjtObj.mjOBJ_SITE, "tool"))]
    hi = idx.harnesses[i]
    best: tuple[float, int, float] | None = None
    for k, v in enumerate(vertex_positions(d, hi)):
        seg = np.diff(v, axis=0)
        L = np.linalg.norm(seg, axis=1)
        t = np.clip(((tip - v[:-1]) * seg).sum(axis=1) / np.maximum(L**2, 1e-12), 0.0, 1.0)
        p = v[:-1] + seg * t[:, None]
        dist = np.linalg.norm(p - tip, axis=1)
        e = int(np.argmin(dist))
        s = float(L[:e].sum() + t[e] * L[e])
        # arc lengths in rest lengths: the cable barely stretches (tests/test_harness.py)
        s *= (hi.spec.trunk if k == 0 else hi.spec.branches[k - 1].length) / float(L.sum())
        if best is None or dist[e] < best[0]:
            best = (float(dist[e]), k, s)
    assert best is not None
    dist, k, s = best
    mid = 0.5 * hi.spec.trunk
    to_middle = abs(s - mid) if k == 0 else abs(hi.spec.branches[k - 1].at - mid) + s
    return {"cable": k, "s": s, "to_middle": to_middle, "distance": dist}
