"""``SimCell``: the MuJoCo bin-picking cell behind the :class:`untwine.cell.Cell` protocol.

One model holds the three bins, the parts of the current scene, the gripper
and a mocap ``lifter`` for weld lifts. ``reset`` rebuilds the model only when
the list of shapes changes; otherwise it reuses it and just re-drops the
parts. Motion primitives are timed trajectories of joint targets followed by
position servos; the approach in free air above the pile is not simulated
(its time is still modelled), everything from the descent on is.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from untwine.cell import Action, Observation, Outcome, failure_label
from untwine.errors import PhysicsError, UntwineError
from untwine.sim.camera import DepthCamera
from untwine.sim.parts import PartShape, expand_parts
from untwine.sim.world import PART_GROUP, BinSpec, CellConfig, ModelIndex, build_spec, index_model
from untwine.vision.depth import DepthFrame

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


def _uniform_quat(rng: np.random.Generator) -> np.ndarray:
    u1, u2, u3 = rng.random(3)
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    return np.array(
        [
            a * math.sin(2 * math.pi * u2),
            a * math.cos(2 * math.pi * u2),
            b * math.sin(2 * math.pi * u3),
            b * math.cos(2 * math.pi * u3),
        ]
    )


class SimCell:
    """The simulated cell. ``reset`` it with parts, then ``observe`` and ``execute``."""

    def __init__(self, config: CellConfig | None = None) -> None:
        self.cfg = config or CellConfig()
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.idx: ModelIndex | None = None
        self.shapes: list[PartShape] = []
        self._camera: DepthCamera | None = None
        self._rng = np.random.default_rng(0)
        self.valid = True
        self.seed: int | None = None
        self.timing: dict[str, float] = {}
        self.sim_time = 0.0
        self._ft_sign = 1.0
        self.frame_callback: Callable[[SimCell], None] | None = None
        self.frame_every = 17  # steps between frame_callback calls (about 30 fps)

    # ------------------------------------------------------------- building
    def _build(self, shapes: list[PartShape]) -> None:
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        spec = build_spec(self.cfg, shapes)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.idx = index_model(self.model, self.cfg, len(shapes))
        self.shapes = list(shapes)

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
        if [id(s) for s in shapes] != [id(s) for s in self.shapes] or self.model is None:
            self._build(shapes)
        assert self.model is not None and self.data is not None
        t1 = time.perf_counter()
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        self.valid = True
        self._park_gripper()
        self._drop_parts()
        t2 = time.perf_counter()
        settle = self.settle(self.cfg.settle_time)
        self.timing = {
            "build_s": t1 - t0,
            "place_s": t2 - t1,
            "settle_s": time.perf_counter() - t2,
            "settle_sim_s": settle,
        }

    def reset_empty(self, shapes: Sequence[PartShape | str]) -> None:
        """Build a scene with ``shapes`` parked far outside the cell (for hand-made tests)."""
        s = expand_parts(list(shapes))
        if [id(x) for x in s] != [id(x) for x in self.shapes] or self.model is None:
            self._build(s)
        assert self.model is not None and self.data is not None
        mujoco.mj_resetData(self.model, self.data)
        self.valid = True
        self._park_gripper()
        mujoco.mj_forward(self.model, self.data)

    def _park_gripper(self) -> None:
        assert self.model is not None and self.data is not None and self.idx is not None
        hx, hy, hz = self.cfg.gripper.home
        self._set_arm((hx, hy, hz, 0.0), 0.0)

    def _set_arm(self, q: Sequence[float], close: float) -> None:
        """Teleport the gripper (free air only) and hold it there."""
        d, idx = self.data, self.idx
        assert d is not None and idx is not None
        for k in range(4):
            d.qpos[idx.arm_qpos[k]] = q[k]
            d.qvel[idx.arm_dofs[k]] = 0.0
            d.ctrl[idx.arm_act[k]] = q[k]
        for k in range(2):
            d.qpos[idx.finger_qpos[k]] = min(close, self._finger_max())
            d.qvel[idx.finger_dofs[k]] = 0.0
            d.ctrl[idx.finger_act[k]] = close

    def _finger_max(self) -> float:
        return 0.5 * self.cfg.gripper.model.max_opening - 0.0005

    def set_part_pose(
        self, i: int, pos: Sequence[float], quat: Sequence[float] = (1, 0, 0, 0)
    ) -> None:
        assert self.data is not None and self.idx is not None
        a = self.idx.part_qpos[i]
        self.data.qpos[a : a + 3] = pos
        q = np.asarray(quat, dtype=np.float64)
        self.data.qpos[a + 3 : a + 7] = q / np.linalg.norm(q)
        b = self.idx.part_dofs[i]
        self.data.qvel[b : b + 6] = 0.0

    def _part_collides(self, i: int) -> bool:
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return False
        g1 = d.contact.geom1[: d.ncon]
        g2 = d.contact.geom2[: d.ncon]
        dist = d.contact.dist[: d.ncon]
        mine = (idx.geom_part[g1] == i) | (idx.geom_part[g2] == i)
        return bool(np.any(mine & (dist < 0.001)))

    def _drop_parts(self) -> None:
        """Random collision-free poses above the main bin, lowest free layer first."""
        for i in range(self.n_parts):  # park everything far away first
            self.set_part_pose(i, (5.0 + 0.3 * i, 5.0, 1.0))
        level = 0.0
        for i in range(self.n_parts):
            z = self._place_part(i, level)
            level = max(level, z - 0.03)

    def _place_part(self, i: int, level: float, bin: str = "main") -> float:
        """Pose part ``i`` at random, collision-free, above ``bin`` from height ``level`` up.

        Returns the height it was placed at (it rises 15 mm every 25 failed tries).
        """
        b = self.cfg.bin(bin)
        rng = self._rng
        shape = self.shapes[i]
        r = shape.bounding_radius
        hx = max(0.5 * b.inner[0] - r - 0.003, 0.0)
        hy = max(0.5 * b.inner[1] - r - 0.003, 0.0)
        z = max(level, r + 0.002)
        for attempt in range(400):
            pos = (b.center[0] + rng.uniform(-hx, hx), b.center[1] + rng.uniform(-hy, hy), z)
            self.set_part_pose(i, pos, _uniform_quat(rng))
            if not self._part_collides(i):
                return z
            if attempt % 25 == 24:
                z += 0.015
        raise UntwineError(f"could not place part {i} ({shape.name}) without collisions")

    def return_parts(self, indices: Sequence[int], settle_time: float = 2.0) -> float:
        """Drop parts ``indices`` back into the main bin from collision-free poses, then settle.

        The replenish task calls this after every attempt so that every attempt faces a
        full bin. Parts are placed above the pile (from 12 cm up, or higher where the pile
        is in the way) in the order given; returns the simulated settling time.
        """
        if self.model is None or self.data is None:
            raise UntwineError("the cell is empty: call reset(parts, seed) first")
        for i in indices:
            if not 0 <= i < self.n_parts:
                raise UntwineError(f"no part {i}: the cell holds {self.n_parts}")
            self.set_part_pose(i, (5.0 + 0.3 * i, 5.0, 1.0))  # out of the way while placing
        for i in indices:
            self._place_part(i, 0.12)
        return self.settle(settle_time)

    def settle(self, max_time: float) -> float:
        """Simulate until every part is slower than ``settle_speed``; return the sim time."""
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        t0 = d.time
        dofs = np.array(idx.part_dofs)
        lin = (dofs[:, None] + np.arange(3)[None, :]).ravel()
        calm_steps = 0
        while d.time - t0 < max_time:
            self.step(25)
            v = np.abs(d.qvel[lin]).max() if len(lin) else 0.0
            calm_steps = calm_steps + 25 if v < self.cfg.settle_speed else 0
            if calm_steps * m.opt.timestep >= 0.2:
                break
        return float(d.time - t0)

    # -------------------------------------------------------------- stepping
    def step(self, n: int = 1) -> None:
        m, d = self.model, self.data
        assert m is not None and d is not None
        if not self.valid:
            raise PhysicsError("the episode is invalid after a physics failure: reset the cell")
        bad_before = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        for k in range(n):
            mujoco.mj_step(m, d)
            if (
                self.frame_callback is not None
                and int(round(d.time / m.opt.timestep)) % self.frame_every == 0
            ):
                self.frame_callback(self)
            if k % 10 == 9 or k == n - 1:
                self._check_health(bad_before)

    def _check_health(self, bad_before: int) -> None:
        d = self.data
        assert d is not None
        if int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > bad_before:
            self.valid = False
            raise PhysicsError("physics blew up (bad accelerations): episode marked invalid")
        if not (np.all(np.isfinite(d.qvel)) and np.all(np.isfinite(d.qpos))):
            self.valid = False
            raise PhysicsError("physics produced NaN: episode marked invalid")
        vmax = float(np.abs(d.qvel).max()) if d.qvel.size else 0.0
        if vmax > self.cfg.physics.max_speed * 10:
            self.valid = False
            raise PhysicsError(f"physics exploded (velocity {vmax:.3g}): episode marked invalid")
        if self.idx is not None and self.idx.part_dofs:
            dofs = np.array(self.idx.part_dofs)
            v = np.abs(d.qvel[(dofs[:, None] + np.arange(3)[None, :]).ravel()]).max()
            if v > self.cfg.physics.max_speed:
                self.valid = False
                raise PhysicsError(f"a part moves at {v:.3g} m/s: episode marked invalid")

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
        """Each part's skeleton polyline in world coordinates, (P_i, 3) float32."""
        assert self.data is not None and self.idx is not None
        out = []
        for i, b in enumerate(self.idx.part_bodies):
            R = self.data.xmat[b].reshape(3, 3)
            p = self.data.xpos[b]
            out.append((self.shapes[i].skeleton.astype(np.float64) @ R.T + p).astype(np.float32))
        return out

    def part_locations(self) -> list[str]:
        """Where each part is: goal, buffer, main or outside (by its lowest skeleton point)."""
        locs = []
        for sk in self.part_skeletons():
            c = sk.mean(axis=0)
            lo = float(sk[:, 2].min())
            where = "outside"
            for b in self.cfg.bins:
                if b.contains(np.array([[c[0], c[1], lo]]), margin=0.005)[0]:
                    where = b.name
                    break
            locs.append(where)
        return locs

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
        # hand centre of mass torque about the site is ~0 (symmetric hand), no torque tare
        return np.concatenate([f - tare, t]).astype(np.float32)

    # ------------------------------------------------------------ observing
    def _cam(self) -> DepthCamera:
        if self._camera is None:
            assert self.model is not None and self.idx is not None
            self._camera = DepthCamera(self.model, self.cfg.camera, self.idx.geom_part)
        return self._camera

    def observe(self, bin: str = "main") -> DepthFrame:
        return self.observe_full(bin, with_mask=False).frame

    def observe_full(self, bin: str = "main", with_mask: bool = True) -> Observation:
        """Depth frame of ``bin`` and the per-pixel part-id mask (-1 background)."""
        if self.model is None or self.data is None or self.idx is None:
            raise UntwineError("the cell is empty: call reset(parts, seed) first")
        self.cfg.bin(bin)
        mujoco.mj_forward(self.model, self.data)
        frame, mask = self._cam().render(
            self.data, self.idx.cameras[bin], rng=self._rng, with_mask=with_mask
        )
        return Observation(frame=frame, mask=mask, bin=bin)

    def observation(self, bin: str = "main", with_mask: bool = True) -> Observation:
        from untwine.sim.observe import observe_bin

        return observe_bin(self, bin, with_mask)

    # ------------------------------------------------------------ executing
    def execute(self, action: Action) -> Outcome:
        """Run a pick, drop or pull and report where every part ended."""
        if self.model is None or self.data is None or self.idx is None:
            raise UntwineError("the cell is empty: call reset(parts, seed) first")
        if not self.valid:
            raise PhysicsError("the episode is invalid after a physics failure: reset the cell")
        t_wall = time.perf_counter()
        before = self.part_locations()
        self._ft: list[np.ndarray] = []
        self._t_start = float(self.data.time)
        self._modelled = 0.0
        info = self._weld_lift(action) if action.lift == "weld" else self._gripper_action(action)
        after = self.part_locations()
        target = "buffer" if action.kind == "drop" else "goal"
        moved = [
            i for i in range(self.n_parts) if before[i] == action.bin and after[i] != action.bin
        ]
        transported = [i for i in range(self.n_parts) if after[i] == target and before[i] != target]
        force = np.array(self._ft, dtype=np.float32).reshape(-1, 7)
        info["wall_s"] = time.perf_counter() - t_wall
        return Outcome(
            action=action,
            moved=moved,
            destinations={i: after[i] for i in range(self.n_parts)},
            transported=transported,
            force=force,
            duration_s=self._modelled,
            failure=failure_label(len(transported)),
            valid=self.valid,
            info=info,
        )

    # the arm's current joint targets
    def _targets(self) -> np.ndarray:
        assert self.data is not None and self.idx is not None
        return np.array(
            [self.data.ctrl[a] for a in self.idx.arm_act] + [self.data.ctrl[self.idx.finger_act[0]]]
        )

    def _clip_ws(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        (x0, x1), (y0, y1), (z0, z1) = self.cfg.gripper.workspace
        return (min(max(x, x0), x1), min(max(y, y0), y1), min(max(z, z0), z1))

    def _record(self) -> None:
        assert self.data is not None
        self._ft.append(np.concatenate([[self.data.time - self._t_start], self.wrench()]))

    def _run_segment(self, wp: Waypoint, wiggle: tuple[float, int] | None = None) -> None:
        """Interpolate joint targets linearly from the current ones to ``wp`` over its duration."""
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        start = self._targets()
        x, y, z = self._clip_ws(wp.x, wp.y, wp.z)
        goal = np.array([x, y, z, wp.yaw, wp.close])
        n = max(1, int(round(wp.duration / m.opt.timestep)))
        self._modelled += wp.duration
        for k in range(1, n + 1):
            s = k / n
            # smooth start and stop (cosine profile): a velocity step shakes parts loose
            q = start + (goal - start) * (0.5 - 0.5 * math.cos(math.pi * s))
            if wiggle is not None:
                amp, count = wiggle
                q[3] += amp * math.sin(math.pi * count * s)
            for j in range(4):
                d.ctrl[idx.arm_act[j]] = q[j]
            d.ctrl[idx.finger_act[0]] = q[4]
            d.ctrl[idx.finger_act[1]] = q[4]
            self.step(1)
            if k % FT_DECIMATION == 0:
                self._record()

    def _hold(self, duration: float) -> None:
        t = self._targets()
        self._run_segment(Waypoint(t[0], t[1], t[2], t[3], t[4], duration))

    def _approach_time(self, x: float, y: float, z: float, yaw: float) -> float:
        gr = self.cfg.gripper
        hx, hy, hz = gr.home
        return max(
            math.hypot(x - hx, y - hy) / gr.speed, abs(z - hz) / gr.vspeed, abs(yaw) / gr.yaw_speed
        )

    def _gripper_action(self, a: Action) -> dict:
        gr, gm = self.cfg.gripper, self.cfg.gripper.model
        b = self.cfg.bin(a.bin)
        half_open = 0.5 * gm.max_opening
        width = gm.max_opening if a.width is None else min(max(a.width, 0.0), gm.max_opening)
        open_q = half_open - 0.5 * width
        z_grasp = max(a.z, 0.001)
        yaw = _wrap_yaw(a.yaw)
        x, y, _ = self._clip_ws(a.x, a.y, z_grasp)
        rim = b.inner[2]
        z_pre = min(max(z_grasp + 0.05, 0.07), rim + 0.05)
        # approach in free air (not simulated, timed)
        self._set_arm((x, y, z_pre, yaw), open_q)
        self._modelled += self._approach_time(x, y, z_pre, yaw)
        descend_t = (z_pre - z_grasp) / 0.15
        self._run_segment(Waypoint(x, y, z_grasp, yaw, open_q, descend_t))
        squeeze = half_open + 0.02  # beyond closed: the force limit sets the grip
        with self.gripping():
            info = self._grip_and_carry(a, x, y, z_grasp, yaw, width, squeeze)
        self._wait_landed(1.0)
        self._set_arm((*gr.home, 0.0), 0.0)
        dest = self.cfg.bin("buffer" if a.kind == "drop" else "goal")
        self._modelled += self._approach_time(
            dest.center[0], dest.center[1], b.inner[2] + 0.08, 0.0
        )
        return info

    def _grip_and_carry(
        self,
        a: Action,
        x: float,
        y: float,
        z_grasp: float,
        yaw: float,
        width: float,
        squeeze: float,
    ) -> dict:
        """Close, (pull,) lift, carry to the goal or buffer bin and open the jaws."""
        gr = self.cfg.gripper
        b = self.cfg.bin(a.bin)
        rim = b.inner[2]
        self._run_segment(Waypoint(x, y, z_grasp, yaw, squeeze, gr.close_time))
        self._hold(0.08)
        info: dict = {"grasp": [x, y, z_grasp, yaw], "width": width}
        held = self._pinched_parts()
        info["pinched"] = held
        if gr.hold_assist:
            for i in held:
                self._engage_hold(i)
        if a.kind == "pull":
            ang = a.pull_angle
            dx, dy = math.cos(ang), math.sin(ang)
            dist = self._pull_limit(b, x, y, yaw, dx, dy, a.pull_distance)
            info["pull_distance"] = dist
            pull_t = max(dist / 0.06, 8 * 0.2 / 1.5)
            self._run_segment(
                Waypoint(x + dx * dist, y + dy * dist, z_grasp + 0.002, yaw, squeeze, pull_t),
                wiggle=(0.1, 8),
            )
            x, y = x + dx * dist, y + dy * dist
            z_grasp += 0.002
        z_lift = rim + 0.08
        self._run_segment(Waypoint(x, y, z_lift, yaw, squeeze, (z_lift - z_grasp) / gr.vspeed))
        dest = self.cfg.bin("buffer" if a.kind == "drop" else "goal")
        carry = math.hypot(dest.center[0] - x, dest.center[1] - y)
        info["closure_lifted"] = float(self.data.qpos[self.idx.finger_qpos[0]])  # type: ignore[union-attr]
        self._run_segment(
            Waypoint(dest.center[0], dest.center[1], z_lift, yaw, squeeze, carry / gr.speed + 0.05)
        )
        self._release_holds()
        self._run_segment(Waypoint(dest.center[0], dest.center[1], z_lift, yaw, 0.0, 0.12))
        return info

    @contextlib.contextmanager
    def gripping(self) -> Iterator[None]:
        """Physics settings for while the jaws hold something (noslip sweeps), then restore."""
        m = self.model
        assert m is not None
        before = int(m.opt.noslip_iterations)
        m.opt.noslip_iterations = max(before, self.cfg.gripper.hold_noslip_iterations)
        try:
            yield
        finally:
            m.opt.noslip_iterations = before

    def _pinched_parts(self) -> list[int]:
        """Parts touched by both finger pads right now."""
        d, idx = self.data, self.idx
        assert d is not None and idx is not None
        touch: list[set[int]] = [set(), set()]
        for c in d.contact[: d.ncon] if d.ncon else []:
            for k, pad in enumerate(idx.pads):
                if c.geom1 == pad and idx.geom_part[c.geom2] >= 0:
                    touch[k].add(int(idx.geom_part[c.geom2]))
                elif c.geom2 == pad and idx.geom_part[c.geom1] >= 0:
                    touch[k].add(int(idx.geom_part[c.geom1]))
        return sorted(touch[0] & touch[1])

    def _engage_hold(self, i: int) -> None:
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        h, b, eq = idx.hand_body, idx.part_bodies[i], idx.holds[i]
        R1 = d.xmat[h].reshape(3, 3)
        q1i = np.zeros(4)
        mujoco.mju_negQuat(q1i, d.xquat[h])
        rq = np.zeros(4)
        mujoco.mju_mulQuat(rq, q1i, d.xquat[b])
        m.eq_data[eq, :] = 0.0
        m.eq_data[eq, 3:6] = R1.T @ (d.xpos[b] - d.xpos[h])
        m.eq_data[eq, 6:10] = rq
        m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1

    def _release_holds(self) -> None:
        d, idx = self.data, self.idx
        assert d is not None and idx is not None
        for eq in idx.holds:
            d.eq_active[eq] = 0

    def _pull_limit(
        self, b: BinSpec, x: float, y: float, yaw: float, dx: float, dy: float, dist: float
    ) -> float:
        """Shorten a pull so the gripper stops before the bin wall."""
        gm = self.cfg.gripper.model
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

    def _wait_landed(self, max_time: float) -> None:
        """Let released parts fall and come to rest (up to ``max_time``)."""
        d, idx = self.data, self.idx
        assert d is not None and idx is not None
        dofs = np.array(idx.part_dofs)
        lin = (dofs[:, None] + np.arange(3)[None, :]).ravel()
        t0 = d.time
        steps = 0
        while d.time - t0 < max_time:
            self.step(1)
            steps += 1
            if steps % FT_DECIMATION == 0:
                self._record()
            if steps >= 100 and steps % 10 == 0 and np.abs(d.qvel[lin]).max() < 0.05:
                break
        self._modelled += float(d.time - t0)

    # -------------------------------------------------------------- weld lift
    def part_under(self, x: float, y: float, forward: bool = True) -> tuple[int, np.ndarray] | None:
        """The part hit by a vertical ray down through (x, y), and the hit point."""
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        if forward:
            mujoco.mj_forward(m, d)
        groups = np.zeros(6, dtype=np.uint8)
        groups[PART_GROUP] = 1
        gid = np.array([-1], dtype=np.int32)
        top = 0.6
        dist = mujoco.mj_ray(
            m, d, np.array([x, y, top]), np.array([0.0, 0.0, -1.0]), groups, 0, -1, gid
        )
        if dist < 0 or gid[0] < 0 or idx.geom_part[gid[0]] < 0:
            return None
        return int(idx.geom_part[gid[0]]), np.array([x, y, top - dist])

    def part_between_jaws(
        self,
        x: float,
        y: float,
        yaw: float,
        width: float | None = None,
        z: float | None = None,
        step: float = 0.0005,
    ) -> tuple[int, np.ndarray] | None:
        """The part a parallel-jaw grasp at (x, y, yaw) would close on, and the point hit.

        Vertical rays over the band the closing jaws sweep (``width`` along the
        closing direction, the finger width across it), from the centre
        outwards. With a fingertip height ``z``, parts whose top there is above
        the fingertips come first (those are what the jaws close on); then, or
        without ``z``, the hit nearest the centre.
        """
        mujoco.mj_forward(self.model, self.data)
        gm = self.cfg.gripper.model
        half = 0.5 * (gm.max_opening if width is None else min(max(width, 0.0), gm.max_opening))
        c, s = math.cos(yaw), math.sin(yaw)
        along = sorted(np.arange(-half, half + 1e-9, step), key=abs)
        across = (
            0.0,
            0.25 * gm.finger_width,
            -0.25 * gm.finger_width,
            0.5 * gm.finger_width,
            -0.5 * gm.finger_width,
        )
        fallback = None
        for t in along:
            for w in across:
                hit = self.part_under(x + t * c - w * s, y + t * s + w * c, forward=False)
                if hit is None:
                    continue
                if z is None or hit[1][2] > z:
                    return hit
                if fallback is None:
                    fallback = hit
        return fallback

    def _weld_lift(self, a: Action) -> dict:
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        gr = self.cfg.gripper
        b = self.cfg.bin(a.bin)
        hit = self.part_between_jaws(a.x, a.y, a.yaw, a.width, z=a.z)
        self._modelled += self._approach_time(a.x, a.y, a.z, 0.0)
        if hit is None:
            self._modelled += 0.5
            return {"weld_part": None}
        part, p = hit
        body = idx.part_bodies[part]
        eq = idx.welds[part]
        # the lifter takes the part's pose: weld with zero anchor and identity relative pose
        d.mocap_pos[idx.lifter_mocap] = d.xpos[body]
        d.mocap_quat[idx.lifter_mocap] = d.xquat[body]
        m.eq_data[eq, :] = 0.0
        m.eq_data[eq, 6] = 1.0
        m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1
        start = d.mocap_pos[idx.lifter_mocap].copy()
        z_lift = b.inner[2] + 0.08
        dz = z_lift - float(p[2])
        self._run_mocap(start, start + np.array([0, 0, dz]), dz / gr.vspeed)
        dest = self.cfg.bin("goal")
        cur = d.mocap_pos[idx.lifter_mocap].copy()
        off = np.array([dest.center[0] - p[0], dest.center[1] - p[1], 0.0])
        self._run_mocap(cur, cur + off, math.hypot(off[0], off[1]) / gr.speed + 0.05)
        d.eq_active[eq] = 0
        self._wait_landed(1.0)
        d.mocap_pos[idx.lifter_mocap] = (0.0, 0.0, 1.5)
        return {"weld_part": part, "weld_point": [float(v) for v in p]}

    def _run_mocap(self, p0: np.ndarray, p1: np.ndarray, duration: float) -> None:
        m, d, idx = self.model, self.data, self.idx
        assert m is not None and d is not None and idx is not None
        n = max(1, int(round(duration / m.opt.timestep)))
        self._modelled += duration
        for k in range(1, n + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * k / n)
            d.mocap_pos[idx.lifter_mocap] = p0 + (p1 - p0) * s
            self.step(1)
            if k % FT_DECIMATION == 0:
                self._record()


def _wrap_yaw(yaw: float) -> float:
    """Parallel jaws are symmetric under a half turn: bring yaw into (-pi/2, pi/2]."""
    y = math.fmod(yaw, math.pi)
    if y > math.pi / 2:
        y -= math.pi
    elif y <= -math.pi / 2:
        y += math.pi
    return y


def bin_interior_mask(
    cfg: CellConfig, frame: DepthFrame, bin: str, margin: float = 0.01
) -> np.ndarray:
    """Pixels of a top-down frame whose floor point lies inside ``bin`` (walls excluded)."""
    b = cfg.bin(bin)
    v, u = np.mgrid[0 : frame.height, 0 : frame.width]
    floor_depth = (
        float(frame.pose[2, 3]) if frame.pose is not None else float(np.nanmax(frame.data))
    )
    p = frame.to_world(u.ravel(), v.ravel(), np.full(u.size, floor_depth))
    inside = (np.abs(p[:, 0] - b.center[0]) <= 0.5 * b.inner[0] - margin) & (
        np.abs(p[:, 1] - b.center[1]) <= 0.5 * b.inner[1] - margin
    )
    return inside.reshape(frame.shape)


def top_grasp_action(
    cell: SimCell, bin: str = "main", kind: str = "pick", lift: str = "gripper"
) -> tuple[Action | None, dict]:
    """The top FGE grasp in ``bin`` as an action (``None`` when nothing is graspable)."""
    from untwine.vision.fge import detect_grasps

    t0 = time.perf_counter()
    frame = crop_to_bin(cell.cfg, cell.observe(bin), bin)
    t1 = time.perf_counter()
    floor_depth = float(frame.pose[2, 3]) if frame.pose is not None else None
    hmap = frame.height_map(floor_depth=floor_depth)
    mask = bin_interior_mask(cell.cfg, frame, bin, margin=0.012)
    grasps = detect_grasps(hmap, gripper=cell.cfg.gripper.model, mask=mask)
    t2 = time.perf_counter()
    timing = {"observe_s": t1 - t0, "detect_s": t2 - t1}
    if not grasps:
        return None, timing
    return Action.from_grasp(grasps[0], hmap, kind=kind, bin=bin, lift=lift), timing  # type: ignore[arg-type]


def crop_to_bin(cfg: CellConfig, frame: DepthFrame, bin: str, margin: float = 0.001) -> DepthFrame:
    """Crop a top-down frame to the bin's inner floor so the walls leave the height map."""
    inside = bin_interior_mask(cfg, frame, bin, margin=margin)
    rows = np.flatnonzero(inside.any(axis=1))
    cols = np.flatnonzero(inside.any(axis=0))
    if len(rows) == 0 or len(cols) == 0:
        raise UntwineError(f"the {bin} bin is not in view of its camera")
    return frame.crop(
        int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)
    )


def hand_wall_clearance(
    cfg: CellConfig, b: BinSpec, x: float, y: float, yaw: float, width: float
) -> float:
    """Room (m) between the hand's footprint at (x, y, yaw), fingers open to ``width``, and
    the nearest wall of bin ``b`` (negative: the palm or a finger would be on the wall)."""
    gm = cfg.gripper.model
    along = max(0.5 * width + gm.finger_thickness, 0.5 * gm.footprint + 0.004)  # palm
    across = max(0.5 * gm.finger_width, 0.012)
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    hx, hy = along * c + across * s, along * s + across * c
    return min(
        0.5 * b.inner[0] - abs(x - b.center[0]) - hx, 0.5 * b.inner[1] - abs(y - b.center[1]) - hy
    )


def skeleton_grasp(cell: SimCell, part: int, kind: str = "pick") -> Action:
    """A grasp across the rod of ``part`` from its known skeleton (full-state oracle).

    Candidates are the skeleton's segment midpoints; the jaws close across the
    local tangent. A candidate is refused when other stretches of the same
    part pass under either finger above the fingertips, or when the hand (open
    fingers and palm) would not clear the walls of the part's bin; among the
    rest the one nearest the part's centre in x-y (least torque in the grasp)
    wins, higher points and then more room to the walls breaking ties (on a
    ring every point is as near the centre).
    """
    gm = cell.cfg.gripper.model
    shape = cell.shapes[part]
    sk = cell.part_skeletons()[part].astype(np.float64)
    seg = np.stack([sk[:-1], sk[1:]], axis=1)
    if shape.closed:
        seg = np.vstack([seg, np.stack([sk[-1:], sk[:1]], axis=1)])
    mids = seg.mean(axis=1)
    centre = sk.mean(axis=0)
    r = shape.radius
    width = 2 * r + 0.012
    dense = np.vstack([np.linspace(a, b, 6) for a, b in seg])
    loc = cell.part_locations()[part]
    box = cell.cfg.bin(loc if loc != "outside" else "main")
    best: tuple[float, Action] | None = None
    for k, p in enumerate(mids):
        t = seg[k, 1] - seg[k, 0]
        if math.hypot(t[0], t[1]) < 0.3 * np.linalg.norm(t):
            continue  # the rod runs steeply: no horizontal closing across it
        yaw = math.atan2(t[1], t[0]) + math.pi / 2
        c, s = math.cos(yaw), math.sin(yaw)
        rel = dense - p
        along = rel[:, 0] * c + rel[:, 1] * s
        across = -rel[:, 0] * s + rel[:, 1] * c
        tip = max(p[2] - 0.5 * r, 0.0015)
        under_finger = (
            (
                np.abs(np.abs(along) - 0.5 * width - 0.5 * gm.finger_thickness)
                < 0.5 * gm.finger_thickness + r
            )
            & (np.abs(across) < 0.5 * gm.finger_width + r)
            & (rel[:, 2] + p[2] + r > tip)
        )
        if under_finger.any():
            continue
        room = hand_wall_clearance(cell.cfg, box, float(p[0]), float(p[1]), yaw, width)
        if room < 0.002:
            continue  # the palm or a finger would land on the wall
        score = -math.hypot(p[0] - centre[0], p[1] - centre[1]) + 0.2 * p[2] + 0.1 * min(room, 0.02)
        if best is None or score > best[0]:
            best = (score, Action(kind, float(p[0]), float(p[1]), float(tip), yaw=yaw, width=width))  # type: ignore[arg-type]
    if best is None:
        raise UntwineError(f"no clear grasp across part {part} ({shape.name})")
    return best[1]
