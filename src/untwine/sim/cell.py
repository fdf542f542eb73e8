"""``SimCell``: the MuJoCo bin-picking cell behind the :class:`untwine.cell.Cell` protocol.

One model holds the three bins, the parts of the current scene, the gripper
and a mocap ``lifter`` for weld lifts. ``reset`` rebuilds the model only when
the list of shapes changes; otherwise it reuses it and just re-drops the
parts (:mod:`untwine.sim.scene`).

This module is the cell's core: the model's lifecycle, stepping with health
checks, settling, state queries and saving / restoring the simulator state,
observing, and ``execute``, which runs one motion primitive
(:mod:`untwine.sim.primitives`) and reports the ``Outcome``. Bin geometry and
the cropped per-bin observation are in :mod:`untwine.sim.bins`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from untwine.cell import HARNESS_ACTIONS, LOOP_KIND, Action, Observation, Outcome, failure_label
from untwine.errors import PhysicsError, UntwineError
from untwine.sim import scene
from untwine.sim.bins import observe_bin
from untwine.sim.camera import DepthCamera
from untwine.sim.harness import HarnessSpec
from untwine.sim.harness_model import tune_twist, vertex_positions
from untwine.sim.parts import PartModel, expand_parts
from untwine.sim.primitives import Primitive, closed_loop, grasp, helix, motion, weld
from untwine.sim.world import BinSpec, CellConfig, ModelIndex, compile_cell, index_model
from untwine.vision.depth import DepthFrame

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""What ``get_state`` saves: everything ``mj_step`` reads from ``mjData``."""
HARNESS_IN_BIN = 0.8
"""Fraction of a harness's vertices that must lie in a bin for it to be in that bin."""
HEALTH_EVERY = 10
"""Steps between speed checks (NaN, spins, part speeds: a blow-up is caught within
20 ms of simulated time); MuJoCo's own resets on bad accelerations are caught after
every :meth:`SimCell.step` call. Motions step one at a time, and a speed check after
each of those steps cost 30 % of an episode's CPU (0.13 ms a check, 0.19 ms a step)."""
_EMPTY = "the cell is empty: call reset(parts, seed) first"


def spill_of(points: np.ndarray, bins: Sequence[BinSpec]) -> str:
    """Where a part that lies in no bin is, from its points (N, 3): ``rim`` when some of them
    are over a bin (a harness draped over a wall, caught on a rim, half out), ``floor`` when
    none are (it fell clear of every bin)."""
    for b in bins:
        if b.holds(points, margin=0.005).any():
            return "rim"
    return "floor"


class SimCell:
    """The simulated cell. ``reset`` it with parts, then ``observe`` and ``execute``.

    Without a ``config`` the cell takes the rigid-part layout (``CellConfig()``) for rigid
    parts and the harness layout (``CellConfig.for_harnesses()``: larger bins) as soon as
    its parts include a wire harness.
    """

    def __init__(self, config: CellConfig | None = None) -> None:
        self._auto_config = config is None
        self.cfg = config or CellConfig()
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.idx: ModelIndex | None = None
        self._twist: np.ndarray | None = None
        self._spin: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._lin: np.ndarray | None = None
        self._unchecked = 0
        """Steps since the last speed check (:meth:`check_health`)."""
        self.shapes: list[PartModel] = []
        self._camera: DepthCamera | None = None
        self._rng = np.random.default_rng(0)
        self.valid = True
        self.seed: int | None = None
        self.timing: dict[str, float] = {}
        self.frame_callback: Callable[[SimCell], None] | None = None
        self.frame_every = 17  # steps between frame_callback calls (about 30 fps)
        self.pinch_ties: dict[int, int] = {}
        """Active pinch ties (equality id -> harness), ``GripperSpec.pinch``."""
        self.pinch_slipped: list[tuple[float, int]] = []
        """(time, harness) of each pinch that slipped since the last reset or state load."""

    # ------------------------------------------------------------- building
    def _build(self, shapes: list[PartModel]) -> None:
        self.close()
        harness = any(isinstance(s, HarnessSpec) for s in shapes)
        if self._auto_config:
            self.cfg = CellConfig.for_harnesses() if harness else CellConfig()
        elif harness and (self.cfg.collision != "capsule" or self.cfg.physics.name != "default"):
            raise UntwineError(
                "the cuboid collision model and the thesis physics are for rigid parts; "
                "a wire harness has its own model"
            )
        self.model = compile_cell(self.cfg, shapes)
        self.data = mujoco.MjData(self.model)
        self.idx = index_model(self.model, self.cfg, shapes)
        self._twist = None
        self._spin = None
        self._lin = None
        self._unchecked = 0
        for h in self.idx.harnesses.values():
            tune_twist(self.model, h)
        self.shapes = list(shapes)

    def _ensure_model(self, shapes: list[PartModel]) -> None:
        """Build the model unless the current one holds exactly ``shapes``."""
        if [id(s) for s in shapes] != [id(s) for s in self.shapes] or self.model is None:
            self._build(shapes)

    def _reset_data(self) -> None:
        """Back to the model's initial state with the gripper parked; the cell is valid."""
        assert self.model is not None and self.data is not None
        mujoco.mj_resetData(self.model, self.data)
        self.pinch_ties.clear()
        self.pinch_slipped.clear()
        self.valid = True
        motion.park_gripper(self)

    def close(self) -> None:
        if self._camera is not None:
            self._camera.close()
            self._camera = None

    @property
    def n_parts(self) -> int:
        return len(self.shapes)

    # ---------------------------------------------------------------- reset
    def reset(self, parts: object, seed: int | None = None) -> None:
        """Drop ``parts`` (``"u_bolt:20"``, shapes, or pairs) into the main bin and settle.

        The same seed and parts give the same settled bin.
        """
        t0 = time.perf_counter()
        shapes = expand_parts(parts)  # type: ignore[arg-type]
        if not shapes:
            raise UntwineError("no parts to drop: give at least one, e.g. 'u_bolt:20'")
        self._ensure_model(shapes)
        t1 = time.perf_counter()
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._reset_data()
        scene.drop_parts(self, self._rng)
        t2 = time.perf_counter()
        settle = self.settle(self.cfg.settle_time)
        self.timing = {
            "build_s": t1 - t0,
            "place_s": t2 - t1,
            "settle_s": time.perf_counter() - t2,
            "settle_sim_s": settle,
        }

    def reset_empty(self, shapes: Sequence[PartModel | str]) -> None:
        """Build a scene with ``shapes`` parked far outside the cell (for hand-made tests)."""
        self._ensure_model(expand_parts(list(shapes)))
        self._reset_data()
        mujoco.mj_forward(self.model, self.data)

    def return_parts(self, indices: Sequence[int], settle_time: float = 2.0) -> float:
        """Drop parts ``indices`` back into the main bin and settle (``scene.return_parts``)."""
        return scene.return_parts(self, self._rng, indices, settle_time)

    def reshuffle(self, indices: Sequence[int]) -> None:
        """Reload harnesses ``indices`` onto the main bin's pile and shuffle the bin, as the
        thesis's operator did between attempts (``scene.reshuffle_harnesses``): the
        harnesses left in the bin keep their tangles."""
        if self.model is None:
            raise UntwineError(_EMPTY)
        scene.reshuffle_harnesses(self, self._rng, indices)

    set_part_pose = scene.set_part_pose  # cell.set_part_pose(i, pos, quat)

    # ------------------------------------------------------- saving the state
    @property
    def rng_state(self) -> dict:
        """The state of the cell's random generator (camera noise, parts dropped back in),
        JSON-ready; assign it to continue the same draws (episode checkpoints)."""
        return self._rng.bit_generator.state

    @rng_state.setter
    def rng_state(self, state: dict) -> None:
        self._rng.bit_generator.state = state

    def get_state(self) -> np.ndarray:
        """The simulator state (``mjSTATE_INTEGRATION``: time, qpos, qvel, controls, warm
        start, equality activations, mocap poses, ...) as a float64 vector for ``set_state``."""
        if self.model is None or self.data is None:
            raise UntwineError(_EMPTY)
        state = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC), dtype=np.float64)
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state saved by ``get_state`` on the same parts; the cell is valid again.

        Sleeping is not part of the state: after this every part is awake.
        """
        if self.model is None or self.data is None:
            raise UntwineError(_EMPTY)
        s = np.ascontiguousarray(state, dtype=np.float64)
        size = mujoco.mj_stateSize(self.model, STATE_SPEC)
        if s.shape != (size,):
            raise UntwineError(
                f"state of shape {s.shape} does not fit this cell's model ({size} values): "
                "save it with get_state after a reset with the same parts"
            )
        # Sleeping is not in the state: a part asleep at the end of the last action would
        # stay frozen in the restored pile until something touched it (and the result of
        # an action would depend on the actions before it). Resetting first wakes every
        # tree, as in a fresh cell.
        mujoco.mj_resetData(self.model, self.data)
        self.pinch_ties.clear()
        self.pinch_slipped.clear()
        mujoco.mj_setState(self.model, self.data, s, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)
        self.valid = True

    # -------------------------------------------------------------- stepping
    def settle(self, max_time: float) -> float:
        """Simulate until every part is slower than ``settle_speed``; return the sim time."""
        m, d = self.model, self.data
        assert m is not None and d is not None and self.idx is not None
        t0 = d.time
        lin = self._linear_dofs()
        calm_steps = 0
        while d.time - t0 < max_time:
            self.step(25)
            v = np.abs(d.qvel[lin]).max() if len(lin) else 0.0
            calm_steps = calm_steps + 25 if v < self.cfg.settle_speed else 0
            if calm_steps * m.opt.timestep >= 0.2:
                break
        return float(d.time - t0)

    def step(self, n: int = 1) -> None:
        m, d = self.model, self.data
        assert m is not None and d is not None
        if not self.valid:
            raise PhysicsError("the episode is invalid after a physics failure: reset the cell")
        bad_before = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        for k in range(n):
            mujoco.mj_step(m, d)
            if self.pinch_ties:
                for i in motion.pinch_slips(self):
                    self.pinch_slipped.append((float(d.time), i))
            if (
                self.frame_callback is not None
                and int(round(d.time / m.opt.timestep)) % self.frame_every == 0
            ):
                self.frame_callback(self)
            self._unchecked += 1
            if self._unchecked >= HEALTH_EVERY or (n > 1 and k == n - 1):
                self._check_health()
        self._check_reset(bad_before)

    def check_health(self) -> None:
        """Check the steps not yet checked (motions step one at a time, and the speed
        check runs every :data:`HEALTH_EVERY` steps across calls)."""
        if self._unchecked:
            self._check_health()

    def _check_reset(self, bad_before: int) -> None:
        """MuJoCo resets the state itself on bad accelerations: caught after every call."""
        d = self.data
        assert d is not None
        if int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > bad_before:
            self.valid = False
            raise PhysicsError("physics blew up (bad accelerations): episode marked invalid")

    def _check_health(self) -> None:
        d = self.data
        assert d is not None
        self._unchecked = 0
        if not (np.all(np.isfinite(d.qvel)) and np.all(np.isfinite(d.qpos))):
            self.valid = False
            raise PhysicsError("physics produced NaN: episode marked invalid")
        qvel = d.qvel
        if self.idx is not None and self.idx.harnesses:
            # a rod's twist DOF spins its light cross-section: 200 rad/s is 1 m/s at the
            # surface of a 5 mm cable, and tumbled piles reach it; give it 10 times the room
            twist = self._twist_dofs()
            if np.abs(qvel[twist]).max() > self.cfg.physics.max_speed * 100:
                self.valid = False
                raise PhysicsError("physics exploded (a cable spins): episode marked invalid")
        # a rigid part's spin is judged by how fast its points move, not in rad/s: a 1 mm
        # rod rolling at 0.3 m/s turns at 300 rad/s about its own axis, and the 200 rad/s
        # limit below marked such bins invalid ("velocity 216") though nothing was wrong
        spin_dofs, points, reach, others = self._spin_geometry()
        w = qvel[spin_dofs]  # (N, 3) angular velocities, body frames
        wn = np.sqrt((w * w).sum(axis=1))
        fast = np.flatnonzero(wn * reach[:, 1] > self.cfg.physics.max_speed)  # bound first
        if len(fast):
            w, wn = w[fast], wn[fast]
            rim = np.linalg.norm(np.cross(w[:, None, :], points[fast]), axis=2).max(axis=1)
            rim = rim + wn * reach[fast, 0]
            k = int(np.argmax(rim))
            if rim[k] > self.cfg.physics.max_speed:
                self.valid = False
                raise PhysicsError(
                    f"physics exploded (a part spins at {wn[k]:.3g} rad/s, "
                    f"{rim[k]:.3g} m/s at its rim): episode marked invalid"
                )
        qvel = qvel[others]
        vmax = float(np.abs(qvel).max()) if qvel.size else 0.0
        if vmax > self.cfg.physics.max_speed * 10:
            self.valid = False
            raise PhysicsError(f"physics exploded (velocity {vmax:.3g}): episode marked invalid")
        lin = self._linear_dofs()
        if len(lin):
            v = np.abs(d.qvel[lin]).max()
            if v > self.cfg.physics.max_speed:
                self.valid = False
                raise PhysicsError(f"a part moves at {v:.3g} m/s: episode marked invalid")

    def _spin_geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For the health check: the rigid parts' angular velocity dofs (N, 3), their
        skeleton points in the body frame (N, P, 3, zero-padded), their tube radius and
        farthest reach from the centre (N, 2), and every other dof but the harnesses'
        twists (the rad/s limit applies there)."""
        if self._spin is None:
            assert self.idx is not None and self.model is not None
            rigid = [i for i, dof in enumerate(self.idx.part_dofs) if dof >= 0]
            n_pts = max((len(self.shapes[i].skeleton) for i in rigid), default=0)
            points = np.zeros((len(rigid), n_pts, 3))
            for k, i in enumerate(rigid):
                sk = self.shapes[i].skeleton
                points[k, : len(sk)] = sk
            dofs = np.array(
                [self.idx.part_dofs[i] + 3 + np.arange(3) for i in rigid], dtype=np.int64
            ).reshape(-1, 3)
            others = np.ones(self.model.nv, dtype=bool)
            others[dofs.ravel()] = False
            if self.idx.harnesses:
                others[self._twist_dofs()] = False
            radius = np.array([float(self.shapes[i].radius) for i in rigid])
            far = np.linalg.norm(points, axis=2).max(axis=1) if n_pts else np.zeros(0)
            self._spin = (
                dofs,
                points,
                np.stack([radius, far + radius], axis=1).reshape(-1, 2),
                np.flatnonzero(others),
            )
        return self._spin

    def _linear_dofs(self) -> np.ndarray:
        if self._lin is None:
            assert self.idx is not None
            self._lin = self.idx.part_linear_dofs()
        return self._lin

    def _twist_dofs(self) -> np.ndarray:
        assert self.idx is not None
        if self._twist is None:
            self._twist = np.concatenate([h.twist_dofs for h in self.idx.harnesses.values()])
        return self._twist

    # ---------------------------------------------------------------- state
    def part_positions(self) -> np.ndarray:
        """(N, 3) float32 world positions of the parts' frames (skeleton centroids)."""
        assert self.data is not None and self.idx is not None
        return self.data.xpos[self.idx.part_bodies].astype(np.float32)

    def part_poses(self) -> list[dict]:
        assert self.data is not None and self.idx is not None
        out = []
        for i, b in enumerate(self.idx.part_bodies):
            out.append(
                {
                    "shape": self.shapes[i].name,
                    "pose": [float(x) for x in (*self.data.xpos[b], *self.data.xquat[b])],
                }
            )
        return out

    def part_skeletons(self) -> list[np.ndarray]:
        """Each part's skeleton polyline in world coordinates, (P_i, 3) float32.

        A harness's skeleton is its trunk (one polyline per part, so that the
        supervisor's crossing analysis applies); ``cable_skeletons`` gives every cable.
        """
        assert self.data is not None and self.idx is not None
        out = []
        for i, b in enumerate(self.idx.part_bodies):
            if i in self.idx.harnesses:
                trunk = self.data.xpos[self.idx.harnesses[i].cable_bodies[0]]
                out.append(trunk.astype(np.float32))
                continue
            R = self.data.xmat[b].reshape(3, 3)
            p = self.data.xpos[b]
            out.append((self.shapes[i].skeleton.astype(np.float64) @ R.T + p).astype(np.float32))
        return out

    def cable_skeletons(self) -> list[tuple[int, np.ndarray]]:
        """(part, polyline) for every cable of every harness, world coordinates, float32:
        the trunk, then the branches, each from its junction (rigid parts: their skeleton)."""
        assert self.data is not None and self.idx is not None
        rigid = self.part_skeletons()
        out: list[tuple[int, np.ndarray]] = []
        for i in range(self.n_parts):
            if i not in self.idx.harnesses:
                out.append((i, rigid[i]))
                continue
            h = self.idx.harnesses[i]
            cables = vertex_positions(self.data, h)
            joints = h.spec.junctions()
            loop_ends = dict(h.spec.loop_ends())
            for k, c in enumerate(cables):
                if k > 0:  # start the branch at its junction on the trunk
                    c = np.vstack([cables[0][joints[k - 1]], c])
                    if k - 1 in loop_ends:  # and end a loop where it rejoins the trunk
                        c = np.vstack([c, cables[0][loop_ends[k - 1]]])
                out.append((i, c.astype(np.float32)))
        return out

    def part_locations(self) -> list[str]:
        """Where each part is: goal, buffer, main or outside (by its lowest skeleton point;
        a harness by its vertices: in a bin when ``HARNESS_IN_BIN`` of them are, as a
        harness whose connector hangs over the rim is still in that bin)."""
        assert self.idx is not None
        locs = []
        for i, sk in enumerate(self.part_skeletons()):
            if i in self.idx.harnesses:
                locs.append(self._harness_location(i))
                continue
            c = sk.mean(axis=0)
            lo = float(sk[:, 2].min())
            where = "outside"
            for b in self.cfg.bins:
                if b.contains(np.array([[c[0], c[1], lo]]), margin=0.005)[0]:
                    where = b.name
                    break
            locs.append(where)
        return locs

    def spills(self, locations: Sequence[str] | None = None) -> dict[int, str]:
        """Where each part outside every bin lies (``locations``: :meth:`part_locations`,
        computed when not given): ``rim`` or ``floor`` (:func:`spill_of`), by a harness's
        vertices or a rigid part's skeleton."""
        assert self.data is not None and self.idx is not None
        locs = self.part_locations() if locations is None else locations
        out: dict[int, str] = {}
        skeletons: list[np.ndarray] | None = None
        for i, where in enumerate(locs):
            if where != "outside":
                continue
            if i in self.idx.harnesses:
                pts = np.vstack(vertex_positions(self.data, self.idx.harnesses[i]))
            else:
                skeletons = skeletons if skeletons is not None else self.part_skeletons()
                pts = skeletons[i]
            out[i] = spill_of(pts, self.cfg.bins)
        return out

    def _harness_location(self, i: int) -> str:
        assert self.data is not None and self.idx is not None
        pts = np.vstack(vertex_positions(self.data, self.idx.harnesses[i]))
        for b in self.cfg.bins:
            if float(np.mean(b.holds(pts, margin=0.005))) >= HARNESS_IN_BIN:
                return b.name
        return "outside"

    # functions of the cell that are also its methods: cell.part_under(x, y), ...
    part_under = weld.part_under
    part_between_jaws = weld.part_between_jaws

    def wrench(self) -> np.ndarray:
        """Tared wrist wrench (Fx, Fy, Fz, Tx, Ty, Tz) in the sensor frame; +Fz = hanging load."""
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        f = d.sensordata[idx.force_adr : idx.force_adr + 3].astype(np.float64)
        t = d.sensordata[idx.torque_adr : idx.torque_adr + 3].astype(np.float64)
        # the sensor reports the force the hand receives from the carriage: at rest it holds
        # up the hand's weight, +z in the world. Remove that (tare) and express the load.
        site_R = d.site_xmat[int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft_site"))]
        R = site_R.reshape(3, 3)
        g = -m.opt.gravity  # upward vector, magnitude g
        tare = R.T @ (idx.hand_mass * g)
        # the hand's centre of mass lies on the tool axis below the site: upright its
        # weight has no torque about the site; a tilted wrist (J3, J4) holds up that torque
        if idx.wrist_qpos:
            site = d.site_xpos[int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft_site"))]
            com = R.T @ (d.subtree_com[idx.hand_body] - site)
            t = t - np.cross(com, tare)
        if m.nflex:
            df, dt = self._flex_load(R)
            f, t = f + df, t + dt
        return np.concatenate([f - tare, t]).astype(np.float32)

    def _flex_load(self, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the wrist sensor misses: MuJoCo 4.0.1 leaves contacts with flexes (harness
        cables) out of the body forces the sensor reads, so their force on the hand and
        fingers is added here (site frame; force and torque about the site, sensor signs)."""
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        site = d.site_xpos[int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft_site"))]
        force, torque = np.zeros(3), np.zeros(3)
        if d.ncon == 0:
            return force, torque
        geom, flex = d.contact.geom[: d.ncon], d.contact.flex[: d.ncon]
        on_hand = np.isin(geom, idx.hand_geoms)
        f6 = np.zeros(6)
        for k in np.flatnonzero(
            (on_hand[:, 0] & (flex[:, 1] >= 0)) | (on_hand[:, 1] & (flex[:, 0] >= 0))
        ):
            mujoco.mj_contactForce(m, d, int(k), f6)
            c = d.contact[int(k)]
            fw = c.frame.reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
            if on_hand[k, 0]:
                fw = -fw  # the hand is geom1: it receives the opposite
            force -= fw  # the carriage holds the load up: the sensor reads its reaction
            torque -= np.cross(c.pos - site, fw)
        return R.T @ force, R.T @ torque

    # ------------------------------------------------------------ observing
    def _cam(self) -> DepthCamera:
        if self._camera is None:
            assert self.model is not None and self.idx is not None
            self._camera = DepthCamera(
                self.model, self.cfg.camera, self.idx.geom_part, self.idx.flex_part
            )
        return self._camera

    def observe(self, bin: str = "main") -> DepthFrame:
        return self.observe_full(bin, with_mask=False).frame

    def observe_full(self, bin: str = "main", with_mask: bool = True) -> Observation:
        """Depth frame of ``bin`` and the per-pixel part-id mask (-1 background)."""
        if self.model is None or self.data is None or self.idx is None:
            raise UntwineError(_EMPTY)
        self.cfg.bin(bin)
        mujoco.mj_forward(self.model, self.data)
        frame, mask = self._cam().render(
            self.data, self.idx.cameras[bin], rng=self._rng, with_mask=with_mask
        )
        return Observation(frame=frame, mask=mask, bin=bin)

    def observation(self, bin: str = "main", with_mask: bool = True) -> Observation:
        """What a policy sees of ``bin``: the frame cropped to it (``bins.observe_bin``)."""
        return observe_bin(self, bin, with_mask)

    # ------------------------------------------------------------ executing
    def execute(self, action: Action) -> Outcome:
        """Run a pick, drop, pull, harness action or closed-loop attempt (``loop``: thesis
        algorithm 3 on the wrist trace) and report where every part ended."""
        if self.model is None or self.data is None or self.idx is None:
            raise UntwineError(_EMPTY)
        if not self.valid:
            raise PhysicsError("the episode is invalid after a physics failure: reset the cell")
        t_wall = time.perf_counter()
        before = self.part_locations()
        trace = motion.Trace.start(self)
        primitive: Primitive = (
            weld.weld_lift
            if action.lift == "weld"
            else helix.harness_action
            if action.kind in HARNESS_ACTIONS
            else closed_loop.loop_attempt
            if action.kind == LOOP_KIND
            else grasp.jaw_grasp
        )
        info = primitive(self, action, trace)
        self.check_health()
        after = self.part_locations()
        target = "buffer" if action.kind == "drop" else "goal"
        moved = [
            i for i in range(self.n_parts) if before[i] == action.bin and after[i] != action.bin
        ]
        transported = [i for i in range(self.n_parts) if after[i] == target and before[i] != target]
        force = trace.force_array()
        spilled = self.spills(after)
        if spilled:  # where the parts outside every bin lie: over a wall or on the floor
            info["spilled"] = spilled
        info["wall_s"] = time.perf_counter() - t_wall
        return Outcome(
            action=action,
            moved=moved,
            destinations={i: after[i] for i in range(self.n_parts)},
            transported=transported,
            force=force,
            duration_s=trace.modelled,
            failure=failure_label(len(transported)),
            valid=self.valid,
            info=info,
        )

    gripping = motion.gripping  # with cell.gripping(): ...
