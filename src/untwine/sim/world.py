"""Typed descriptions of the cell and the MjSpec code that assembles them into a model.

Layout (metres, world frame): the main bin's floor centre is the origin, the
buffer bin sits beside it on +y and the goal bin on -y, all floors at z = 0,
as in the thesis's cell (one arm serving three bins in a row). Static bin
geoms live in the worldbody so that sleeping piles cost nothing. The gripper
hangs from a carriage driven in x, y, z and yaw by position-servoed joints;
below the carriage the ``hand`` body carries the wrist force/torque site and
the two fingers on slide joints.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from untwine.sim.arm import SUPPORT_TOOL, SupportSpec, WristSpec
from untwine.sim.harness import HarnessSpec
from untwine.sim.harness_model import HarnessIndex, add_harness, index_harness, rest_plastic
from untwine.sim.part_geoms import check_collision, segment_boxes
from untwine.sim.parts import PartModel, PartShape
from untwine.vision.grasp import GripperModel

# collision bits
_PART, _BIN, _GRIPPER = 1, 2, 4
GRIPPER_GROUP = 3  # geom group hidden from the depth camera
HELD_ABOVE_RIM = 0.10
"""m above a bin's rim up to which a point over its floor still counts as in it (``holds``)."""
N_PINCH = 4
"""Pinch ties in a harness model: the two ends of the pinched edge, for up to two cables
(and one weld, ``pinch_weld``, for a pinched connector or junction)."""
LID_PARKED_Z = -0.6  # m, where the harness bin's lid waits (below the ground)
PART_GROUP = 1


@dataclass(frozen=True)
class BinSpec:
    """A box bin open at the top: ``inner`` size (x, y, z) and floor ``center`` (x, y)."""

    name: str
    center: tuple[float, float]
    inner: tuple[float, float, float] = (0.225, 0.225, 0.225)
    wall: float = 0.01
    floor: float = 0.05
    """Floor slab thickness below z = 0. Thick on purpose: a rod dropped into a bin from
    above the rim moves ~5 mm per step at impact; through a 1 cm slab its centre could
    pass the slab's middle and be pushed out below, stuck in the floor and unliftable."""
    friction: float = 0.40  # table 3.2: static 0.40 (dynamic 0.35)

    def contains(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which points (N, 3) lie inside the bin's inner box (up to its rim)."""
        p = np.atleast_2d(p)
        hx, hy = 0.5 * self.inner[0] + margin, 0.5 * self.inner[1] + margin
        return (
            (np.abs(p[:, 0] - self.center[0]) <= hx)
            & (np.abs(p[:, 1] - self.center[1]) <= hy)
            & (p[:, 2] >= -0.02)
            & (p[:, 2] <= self.inner[2] + margin)
        )

    def holds(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which points (N, 3) lie over the bin's floor, up to ``HELD_ABOVE_RIM`` above its rim:
        a cable loop standing a little above the rim of the bin it lies in is in that bin."""
        p = np.atleast_2d(p)
        hx, hy = 0.5 * self.inner[0] + margin, 0.5 * self.inner[1] + margin
        return (
            (np.abs(p[:, 0] - self.center[0]) <= hx)
            & (np.abs(p[:, 1] - self.center[1]) <= hy)
            & (p[:, 2] >= -0.02)
            & (p[:, 2] <= self.inner[2] + HELD_ABOVE_RIM)
        )


def default_bins() -> tuple[BinSpec, ...]:
    return (
        BinSpec("main", (0.0, 0.0)),
        BinSpec("buffer", (0.0, 0.27)),
        BinSpec("goal", (0.0, -0.27)),
    )


@dataclass(frozen=True)
class CameraSpec:
    """A top-down pinhole depth camera ``distance`` metres above each bin floor."""

    width: int = 512
    height: int = 512
    distance: float = 0.70
    fovy_deg: float = 22.0
    noise: bool = False
    noise_sigma: float = 0.0005  # metres, Gaussian depth noise
    edge_jump: float = 0.004  # metres between neighbours that counts as a depth edge
    edge_dropout: float = 0.6  # probability that an edge pixel goes missing
    random_dropout: float = 0.002  # probability that any pixel goes missing


@dataclass(frozen=True)
class GripperSpec:
    """Parallel-jaw gripper; its geometry is the perception model's :class:`GripperModel`."""

    model: GripperModel = field(default_factory=GripperModel)
    finger_length: float = 0.045
    grip_force: float = 20.0  # N per finger (force limit of the finger actuators)
    coupled: bool = False
    """Both fingers on one drive, as a real parallel gripper's (finger b follows finger a
    through a joint equality, one actuator of twice the force limit squeezes): a sideways
    load on the held object meets the mechanism, not the grip force. False: each finger
    has its own force-limited actuator, and a sideways load larger than the grip pushes
    both fingers over together."""
    pad_friction: float = 1.0
    pad_torsion: float = 0.03  # m, torsional friction length of the finger pads
    close_time: float = 0.30  # s, closing target ramp
    # Pad contacts: the probe's very hard pads (solimp 0.99/0.999 over 0.2 mm, solref 5 ms,
    # 2.5 steps) made the squeezed rod chatter (0.6 mm in and out, contact lost every 35 ms)
    # and drop about half of some shapes; 10 ms (5 steps) and solimp 0.95/0.99 hold steadily.
    pad_solref: tuple[float, float] = (0.01, 1.0)
    pad_solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    pad_condim: int = 6
    # noslip iterations while the jaws are closed (grasp to release): soft friction alone
    # lets a 3-D hook turn out of the jaws; 3 sweeps stop that, settling runs without
    hold_noslip_iterations: int = 3
    # impratio while the jaws are closed (None: the physics' own). Soft friction creeps on
    # light rod vertices: with impratio 1 a pinched cable slid down out of the pads once the
    # harness hung free (tangential force a tenth of the normal); 10 holds it (0.2 mm of
    # creep over a 0.35 m lift). Not always on: tumbling a pile with it spun twist DOFs to
    # 200 rad/s.
    hold_impratio: float | None = None
    # hold_assist welds a part pinched by both pads to the hand until the jaws open; with the
    # pads above, friction alone holds every catalog shape, so it is off by default
    hold_assist: bool = False
    pinch: bool = False
    """Harness pinch: when both pads pinch a harness cable, the cable's edge between them is
    tied to the hand (two ``connect`` equalities, at the pose it has in the jaws) until the
    load along the pads' plane exceeds what they can hold by friction, ``2 pad_friction
    grip_force``; then the tie lets go and the cable slips (friction alone from there).
    Along the closing axis the jaws' mechanism holds it, as a real gripper's drive does:
    with two independent force-limited fingers a 4 N sideways drag pushed both over
    together and the cable left the jaws in the helix (see docs/harness.md)."""
    speed: float = 0.5  # m/s, horizontal
    vspeed: float = 0.25  # m/s, vertical
    yaw_speed: float = 3.0  # rad/s
    workspace: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
        (-0.16, 0.16),
        (-0.42, 0.42),
        (0.0, 0.45),
    )
    home: tuple[float, float, float] = (0.0, 0.0, 0.40)
    lift_clearance: float = 0.08  # m above the rim that a pick lifts to
    release_clearance: float | None = None
    """m above the destination bin's rim where a pick lowers its load before opening
    (None: it opens at the lift height)."""
    extra_depth: float = 0.0
    """m the fingertips go below a pick's ``z`` (never below the floor). The harness cell
    goes one cable radius deeper: with the tips at the height FGE gives (about a cable's
    centre) the pads held the rod by its lower edge and squeezed it out downwards."""
    carry_hold: float = 0.0
    """s to hold still over the destination bin before lowering (0: lower at once)."""
    hang_clearance: float | None = None
    """With harnesses in the cell, a pick lifts at least this far above the rim plus the
    longest harness's ``reach`` (None: ``lift_clearance`` only); see ``grasp.lift_height``."""
    lift_hold: float = 0.0
    """s to hold still at the top of a pick's lift before carrying (0: carry at once); the
    mean wrist F_z over its second half is reported as ``Outcome.info["fz_lifted"]``."""
    wrist: WristSpec | None = None
    """The main arm's wrist joints J3, J4 above the yaw (:mod:`untwine.sim.arm`; the swing
    drives them). None: the yaw hinge sits on the carriage, as in the rigid-part cell."""


@dataclass(frozen=True)
class HelixSpec:
    """Helix parameters relative to the bin centre (m); speeds of the simulated motion."""

    c: tuple[float, float] = (0.0, 0.0)
    r_x: float = 0.10
    r_y: float = 0.225
    h0: float = 0.75
    """Height above the main bin's floor where the helix starts (m). The thesis gives
    0.32 m in its robot's frame (about 0.37 m above its bin's floor, by the author's cell
    configuration); at 0.32 m here the held harness_74's lower half swept through the
    pile and wound the others round it (a_tfs 28 of table 4.1's first 40 piles, as many
    as a_dl; 32 of 40 at 0.75 m).
    At 0.75 m it hangs clear of the pile, the neighbours it carries hang below it and the
    circling sheds them (docs/harness.md, "The helix above the pile")."""
    h: float = 0.14
    full_angle: float = 4 * math.pi
    speed: float = 0.3  # m/s along the helix
    spin_speed: float = 3.0  # rad/s

    def height(self, phi: float | np.ndarray) -> float | np.ndarray:
        """Height after ``phi`` rad of helix."""
        return self.h0 + self.h * np.asarray(phi) / self.full_angle


@dataclass(frozen=True)
class PhysicsSpec:
    timestep: float = 0.002
    part_friction: float = 0.30  # table 3.2: static 0.30 (dynamic 0.25)
    solref: tuple[float, float] = (0.005, 1.0)
    # The probe's CG + impratio 10 + noslip let a 20 N grip squeeze through a 6 mm rod in this
    # model (mm of penetration, parts squirting out); Newton with impratio 1 holds it (0.6 mm).
    solver: str = "newton"
    impratio: float = 1.0
    noslip_iterations: int = 0
    iterations: int = 40
    ls_iterations: int = 12
    sleep_tolerance: float = 0.01
    max_speed: float = 20.0  # m/s; faster means the physics blew up
    cone: str = "elliptic"
    """Friction cone of the cell's physics ("elliptic" or "pyramidal")."""
    # Cells with a harness step at ``harness_timestep`` (None: ``timestep``), piles and
    # actions alike. The constraint solver is ~90 % of a step; 4 ms halves the steps and
    # costs 1.15-1.6x per step (Newton needs a few more iterations), so a simulated second
    # of a 15-harness pile costs ~0.6x (a_tfs on one pile: 152 -> 94 CPU s; FGE's top grasp
    # held in 9/10 piles, as at 2 ms; the grasped harness left the jaws at the same moment
    # of the helix). Contact time constants below 2 dt are raised to 2 dt by MuJoCo: the
    # harness model's 5 ms cable contacts become 8 ms, the pads' 10 ms stay.
    harness_timestep: float | None = 0.004
    # Harness piles are generated (dropped, tumbled, settled) with their own friction cone:
    # a pyramidal cone costs about half an elliptic one (tumbling 15 harness_74 at 4 ms:
    # 11.3 -> 5.5 CPU s per simulated s). The actions keep the elliptic cone: with a
    # pyramidal one the grasped harness left the jaws under the helix's drag in every a_tfs
    # tried (4 piles; at 2.3-2.6 s on one where elliptic held it to 6.2 s, whatever the pad
    # friction 1-2, grip force 10-15 N, impratio 10-50 or pad condim 3-6; on another
    # elliptic held it through the whole action). None keeps the cell's.
    pile_cone: str | None = "pyramidal"
    name: str = "default"
    """Which preset this is (``PHYSICS_PRESETS``), recorded in logs and reports."""
    part_density: float | None = None
    """kg/m^3 for every rigid part (None: each part's own, steel for the catalog)."""
    bin_solref: tuple[float, float] | None = None
    """Contact solref of the bins and the ground (None: MuJoCo's default, 0.02 s / 1)."""

    @classmethod
    def thesis(cls) -> PhysicsSpec:
        """Table 3.2's parameters: object density 1 g/cm^3, restitution 0.4 (objects) and
        0.05 (bin), frictions 0.30 / 0.40 (the defaults already; MuJoCo has one friction
        coefficient, the static one is used). MuJoCo has no restitution coefficient: a
        contact's solref damping ratio sets how much of the impact speed comes back
        (``THESIS_DAMPRATIO`` and docs/benchmarks.md for the mapping and the measured
        bounce)."""
        return cls(
            name="thesis",
            part_density=1000.0,
            solref=(THESIS_TIMECONST, THESIS_DAMPRATIO["part"]),
            bin_solref=(THESIS_TIMECONST, THESIS_DAMPRATIO["bin"]),
        )


CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


THESIS_TIMECONST = 0.02
"""s, contact time constant of the thesis physics (parts and bins alike, so that a
part-bin contact mixes only the damping ratios)."""
THESIS_DAMPRATIO = {"part": 0.29, "bin": 0.83}
"""Contact damping ratios of the thesis physics. MuJoCo mixes two geoms' solref by their
``solmix`` weights (equal here: the mean), as PhysX's default ``average`` combine mode
mixes restitutions: part-part contacts get the part's ratio (restitution 0.40), part-bin
contacts the mean (restitution (0.40 + 0.05) / 2 = 0.225). Measured with
``benchmarks/bounce.py``."""
PHYSICS_PRESETS = ("default", "thesis")


def physics_preset(name: str) -> PhysicsSpec:
    """The physics of a preset name: ``default`` (steel parts, stiff damped contacts) or
    ``thesis`` (table 3.2)."""
    if name == "default":
        return PhysicsSpec()
    if name == "thesis":
        return PhysicsSpec.thesis()
    from untwine.errors import UntwineError

    raise UntwineError(f"unknown physics {name!r}; known: {', '.join(PHYSICS_PRESETS)}")


HARNESS_BIN = (0.40, 0.56, 0.20)
"""Inner size (x, y, z) of the harness bins (m). The thesis gives none; the helix of
sec. 4.4.2 (r_x = 0.10 m, r_y = 0.225 m about the bin centre) fits inside with a
finger's clearance, and a 74 cm harness lies in it with one bend."""


HARNESS_GOAL_BIN = (0.60, 0.80, 0.20)
"""Inner size of the harness cell's goal bin (m), larger than the parts bin: a stiff curled
harness lowered into a 0.40 x 0.56 m bin stood in arches over its rim (harness_120's flat
rest shape alone needs 0.445 x 0.52 m), and a placement that fails for want of room says
nothing about the action that separated the harness. The thesis gives no bin sizes."""


def harness_bins() -> tuple[BinSpec, ...]:
    sx, sy, _ = HARNESS_BIN
    gap = sy + 0.10
    goal = 0.5 * sy + 0.10 + 0.5 * HARNESS_GOAL_BIN[1]
    # 3 cm walls: a rod tumbled against a 1 cm wall can pass through it
    return (
        BinSpec("main", (0.0, 0.0), HARNESS_BIN, wall=0.03),
        BinSpec("buffer", (0.0, gap), HARNESS_BIN, wall=0.03),
        BinSpec("goal", (0.0, -goal), HARNESS_GOAL_BIN, wall=0.03),
    )


@dataclass(frozen=True)
class CellConfig:
    bins: tuple[BinSpec, ...] = field(default_factory=default_bins)
    camera: CameraSpec = field(default_factory=CameraSpec)
    gripper: GripperSpec = field(default_factory=GripperSpec)
    physics: PhysicsSpec = field(default_factory=PhysicsSpec)
    helix: HelixSpec = field(default_factory=HelixSpec)
    settle_time: float = 4.0  # s, longest simulated settling
    settle_speed: float = 0.02  # m/s, a pile is settled when every part is slower
    collision: str = "capsule"
    """Collision model of the rigid parts: ``capsule`` or ``cuboid`` (the thesis's,
    :mod:`untwine.sim.part_geoms`)."""
    support: SupportSpec | None = None
    """The support arm for regrasping (harness cell only; None: no second arm)."""

    def with_settings(self, collision: str | None = None, physics: str | None = None) -> CellConfig:
        """This configuration with a collision model and a physics preset (None: keep)."""
        out = self
        if collision is not None:
            out = dataclasses.replace(out, collision=check_collision(collision))
        if physics is not None:
            out = dataclasses.replace(out, physics=physics_preset(physics))
        return out

    @property
    def settings(self) -> dict[str, str]:
        """The named settings, for logs: collision model and physics preset."""
        return {"collision": self.collision, "physics": self.physics.name}

    @classmethod
    def for_harnesses(cls) -> CellConfig:
        """The harness cell: larger bins (``HARNESS_BIN``), a wider camera view, a longer
        reach, longer settling."""
        reach = HARNESS_BIN[1] + 0.10 + 0.5 * HARNESS_BIN[1]
        return cls(
            bins=harness_bins(),
            camera=CameraSpec(distance=0.90, fovy_deg=40.0),
            gripper=GripperSpec(
                workspace=(
                    (-0.5 * HARNESS_BIN[0], 0.5 * HARNESS_BIN[0]),
                    (-reach, reach),
                    (0.0, 1.6),
                ),
                home=(0.0, 0.0, 0.55),
                # 0.8 m: a 74 cm harness held near its middle hangs clear of the bins; held
                # anywhere, any harness hangs free 3 cm above the rims (harness_120: 1.5 m;
                # at 0.8 m its ends stayed on the floor and it ended draped over the rims)
                lift_clearance=0.60,
                hang_clearance=0.03,
                vspeed=0.5,
                # 1.2 s: a 1.2 m harness still swings after 0.6 s (F_z 7 % off)
                lift_hold=1.2,
                hold_noslip_iterations=0,  # MuJoCo 4.0.1: no noslip with flexes
                # 20 N pressed the 1.6 g rod vertices 3 mm into the pads; 10 N: 1.7 mm
                grip_force=10.0,
                hold_impratio=10.0,
                pinch=True,
                # fingertips 8 mm below FGE's height: at 16 mm (until the fourteenth
                # session; chosen before the pinch tie) the pads reached a cable lying under
                # the grasped one, and 14 of 160 closes on 20 piles held two harnesses; at
                # 8 mm 1 of 160, as many holding one (136 against 125; docs/harness.md)
                extra_depth=0.008,
                # open 8 cm above the goal floor, inside it: opened at the rim, 1.2 m
                # harnesses ended across it (harness_120 5/10 -> 6/10 with lift_hold 1.2)
                release_clearance=-0.12,
                wrist=WristSpec(),
            ),
            settle_time=6.0,
            support=SupportSpec(),
        )

    def bin(self, name: str) -> BinSpec:
        for b in self.bins:
            if b.name == name:
                return b
        from untwine.errors import UntwineError

        raise UntwineError(f"unknown bin {name!r}; known: {', '.join(b.name for b in self.bins)}")


@dataclass
class SupportIndex:
    """Ids of the support arm: joints x, y, z, yaw, its fingers, pads and hand body."""

    qpos: list[int]
    dofs: list[int]
    act: list[int]
    finger_qpos: list[int]
    finger_dofs: list[int]
    finger_act: list[int]
    pads: tuple[int, int]
    hand_body: int
    hand_geoms: np.ndarray
    pinches: list[int] = field(default_factory=list)
    """The support gripper's two pinch ties (harness cells with ``GripperSpec.pinch``)."""


@dataclass
class ModelIndex:
    """Ids into the compiled model that the cell needs."""

    part_bodies: list[int]
    part_qpos: list[int]
    part_dofs: list[int]
    arm_qpos: list[int]  # x, y, z, yaw
    arm_dofs: list[int]
    finger_qpos: list[int]
    finger_dofs: list[int]
    arm_act: list[int]
    finger_act: list[int]
    hand_body: int
    lifter_mocap: int
    welds: list[int]
    holds: list[int]
    pads: tuple[int, int]
    force_adr: int
    torque_adr: int
    geom_part: np.ndarray  # geom id -> part index or -1
    cameras: dict[str, int]
    hand_mass: float
    fingertip_offset: float  # carriage joint z minus fingertip z (0 by construction)
    harnesses: dict[int, HarnessIndex] = field(default_factory=dict)
    """Part index -> the harness's ids. A harness has no free joint of its own: its
    ``part_qpos``, ``part_dofs``, ``welds`` and ``holds`` entries are -1 and its
    ``part_bodies`` entry is the trunk's middle vertex."""
    flex_part: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """Flex id -> part index."""
    hand_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """Geoms of the hand and fingers (below the wrist sensor)."""
    pinches: list[int] = field(default_factory=list)
    """The pinch ties' equality ids (``GripperSpec.pinch``; empty without harnesses)."""
    pinch_weld: int = -1
    """The pinch's weld for a connector or junction between the pads (-1: none)."""
    wrist_qpos: list[int] = field(default_factory=list)
    """J3, J4 of the main arm's wrist (``GripperSpec.wrist``; empty without)."""
    wrist_dofs: list[int] = field(default_factory=list)
    wrist_act: list[int] = field(default_factory=list)
    support: SupportIndex | None = None
    """The support arm's ids (``CellConfig.support``; None without)."""

    def main_qpos(self) -> list[int]:
        """``qpos`` addresses of the main arm's joints in chain order (x, y, z, J3, J4,
        yaw; x, y, z, yaw without a wrist)."""
        return [*self.arm_qpos[:3], *self.wrist_qpos, self.arm_qpos[3]]

    def main_dofs(self) -> list[int]:
        return [*self.arm_dofs[:3], *self.wrist_dofs, self.arm_dofs[3]]

    def main_act(self) -> list[int]:
        return [*self.arm_act[:3], *self.wrist_act, self.arm_act[3]]

    def part_linear_dofs(self) -> np.ndarray:
        """Indices into ``qvel`` of the parts' linear velocities (x, y, z of each rigid
        part, then of every vertex and rigid body of each harness)."""
        dofs = np.array([d for d in self.part_dofs if d >= 0], dtype=np.int64)
        rigid = (dofs[:, None] + np.arange(3)[None, :]).ravel()
        if not self.harnesses:
            return rigid
        return np.concatenate([rigid, *(h.linear_dofs() for h in self.harnesses.values())])

    def contact_parts(self, geom: np.ndarray, flex: np.ndarray) -> np.ndarray:
        """Part index (or -1) of each side of contacts with ``geom`` / ``flex`` ids (N, 2)."""
        g = np.asarray(geom)
        f = np.asarray(flex)
        out = np.where(g >= 0, self.geom_part[np.clip(g, 0, None)], -1)
        if len(self.flex_part):
            out = np.where(f >= 0, self.flex_part[np.clip(f, 0, None)], out)
        return out


def build_spec(cfg: CellConfig, shapes: list[PartModel]) -> mujoco.MjSpec:
    """Assemble the cell with ``shapes`` (one part each: rigid or harness) into an MjSpec.

    With a harness among them the integrator is ``discrete`` (MuJoCo's elastic rods
    reject the implicit ones); rigid-only cells keep ``implicitfast``.
    """
    ph, _gr = cfg.physics, cfg.gripper
    spec = mujoco.MjSpec()
    spec.modelname = "untwine_cell"
    spec.compiler.degree = False
    opt = spec.option
    any_harness = any(isinstance(s, HarnessSpec) for s in shapes)
    opt.timestep = (
        ph.harness_timestep if any_harness and ph.harness_timestep is not None else ph.timestep
    )
    opt.integrator = (
        mujoco.mjtIntegrator.mjINT_DISCRETE
        if any_harness
        else mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    )
    opt.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[
        ph.solver
    ]
    opt.cone = CONES[ph.cone]
    opt.impratio = ph.impratio
    opt.noslip_iterations = ph.noslip_iterations
    opt.iterations = ph.iterations
    opt.ls_iterations = ph.ls_iterations
    opt.sleep_tolerance = ph.sleep_tolerance
    opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.visual.global_.offwidth = max(cfg.camera.width, 640)
    spec.visual.global_.offheight = max(cfg.camera.height, 480)
    # software (Mesa) rendering: no multisampling (depth is read unchanged without it) and
    # coarser capsule meshes (depth within 0.13 mm at the 99th percentile) halve a render
    spec.visual.quality.offsamples = 0
    spec.visual.quality.numslices = 16
    spec.visual.quality.numstacks = 8
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 5.0
    spec.stat.extent = 1.0
    spec.stat.center = [0.0, 0.0, 0.1]

    wb = spec.worldbody
    ground = wb.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[1.0, 1.0, 0.1],
        pos=[0, 0, -0.012],
        rgba=[0.35, 0.35, 0.38, 1],
    )
    ground.contype, ground.conaffinity = _BIN, _PART | _GRIPPER
    ground.friction = [0.5, 0.005, 0.0001]
    if ph.bin_solref is not None:
        ground.solref = list(ph.bin_solref)
    light = wb.add_light(pos=[0.0, 0.0, 1.5], dir=[0, 0, -1])
    light.diffuse = [0.8, 0.8, 0.8]

    for b in cfg.bins:
        _add_bin(wb, b, lid=any_harness and b.name == "main", solref=ph.bin_solref)
        cam = wb.add_camera(
            name=f"cam_{b.name}", pos=[b.center[0], b.center[1], cfg.camera.distance]
        )
        cam.fovy = cfg.camera.fovy_deg
        cam.quat = [1, 0, 0, 0]  # looks along world -z, image x = world +x, image up = world +y

    for i, shape in enumerate(shapes):
        if isinstance(shape, HarnessSpec):
            add_harness(spec, i, shape, _part_color(i), PART_GROUP)
            continue
        body = wb.add_body(name=f"part{i}", pos=[0, 0, 1.0 + 0.2 * i])
        body.add_freejoint(name=f"part{i}_free")
        _add_part_geoms(body, i, shape, cfg)

    _add_gripper(spec, cfg)

    if any_harness and cfg.gripper.pinch:
        # the cable end of each tie is set when it engages; the support gripper has two
        # (one cable)
        ties = [(f"pinch{k}", "hand") for k in range(N_PINCH)]
        if cfg.support is not None:
            ties += [(f"sup_pinch{k}", "sup_hand") for k in range(2)]
        for name, hand in ties:
            tie = spec.add_equality(
                name=name,
                type=mujoco.mjtEq.mjEQ_CONNECT,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1=hand,
                name2="world",
                active=False,
            )
            tie.solref = [0.005, 1.0]
        grip = spec.add_equality(  # a pinched connector or junction: welded to the hand
            name="pinch_weld",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1="hand",
            name2="world",
            active=False,
        )
        wdata = np.zeros(len(grip.data))
        wdata[6] = 1.0
        wdata[10] = 1.0
        grip.data = wdata
        grip.solref = [0.005, 1.0]

    lifter = wb.add_body(name="lifter", mocap=True, pos=[0.0, 0.0, 1.5])
    lifter.add_site(name="lifter_site", size=[0.002, 0, 0], group=GRIPPER_GROUP)
    for i, shape in enumerate(shapes):
        if isinstance(shape, HarnessSpec):
            continue  # no weld lift or hold assist for harnesses
        eq = spec.add_equality(
            name=f"weld{i}",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1="lifter",
            name2=f"part{i}",
            active=False,
        )
        data = np.zeros(11 if len(eq.data) < 12 else len(eq.data))
        data[6] = 1.0  # identity relative quaternion (overwritten when the weld engages)
        data[10] = 1.0  # torquescale
        eq.data = data
        eq.solref = [0.01, 1.0]
        hold = spec.add_equality(
            name=f"hold{i}",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1="hand",
            name2=f"part{i}",
            active=False,
        )
        hold.data = data
        hold.solref = [0.005, 1.0]
    return spec


def _add_part_geoms(body: mujoco.MjsBody, i: int, shape: PartShape, cfg: CellConfig) -> None:
    """Rigid part ``i``'s geoms (capsules or cuboids, ``cfg.collision``) on ``body``."""
    ph = cfg.physics
    density = ph.part_density if ph.part_density is not None else shape.density
    rgba = _part_color(i)
    r = float(shape.radius)
    if check_collision(cfg.collision) == "capsule":
        for k, (a, bpt) in enumerate(shape.segments.astype(np.float64)):
            body.add_geom(
                name=f"part{i}_c{k}",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[*a, *bpt],
                size=[r, 0, 0],
                # mass of the cylinder part only: the caps overlap at the joints
                mass=density * math.pi * r**2 * float(np.linalg.norm(bpt - a)),
                rgba=rgba,
                group=PART_GROUP,
            )
    else:
        for k, box in enumerate(segment_boxes(shape)):
            body.add_geom(
                name=f"part{i}_c{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=box.center,
                quat=box.quat,
                size=box.half,
                # square cross-section along the skeleton, joints counted once
                mass=density * (2 * r) ** 2 * box.length,
                rgba=rgba,
                group=PART_GROUP,
            )
    for g in body.geoms:
        g.contype, g.conaffinity = _PART, _PART | _BIN | _GRIPPER
        g.friction = [ph.part_friction, 0.003, 0.0001]
        g.solref = list(ph.solref)
        g.condim = 3


MIN_INERTIA_RATIO = 0.05
"""Smallest principal moment of inertia of a rigid part, as a fraction of its largest.
A thin straight rod has almost none about its own axis (m r^2 / 2: a 6 cm rod of 0.6 mm
radius, 1/1700 of the others); contacts on its surface then spin it up about that axis
until the step diverges (18,700 rad/s, then NaN: ``benchmarks/custom_part_blowups.py
--family thin_rod``). Raising that moment to this fraction slows the rod's roll and
keeps the step stable; every catalog shape is above it already (j_hook, the lowest, 0.14)."""


def compile_cell(cfg: CellConfig, shapes: list[PartModel]) -> mujoco.MjModel:
    """``build_spec`` compiled, with every rigid part's inertia bounded below by
    ``MIN_INERTIA_RATIO`` (parts that need it get an explicit inertia; the model is
    compiled again only then)."""
    spec = build_spec(cfg, shapes)
    model = spec.compile()
    changed = False
    for i, shape in enumerate(shapes):
        if isinstance(shape, HarnessSpec):
            continue
        b = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"part{i}"))
        inertia = model.body_inertia[b].astype(np.float64)
        floor = MIN_INERTIA_RATIO * float(inertia.max())
        if float(inertia.min()) >= floor:
            continue
        body = spec.body(f"part{i}")
        body.explicitinertial = True
        body.mass = float(model.body_mass[b])
        body.ipos = model.body_ipos[b].astype(np.float64)
        body.iquat = model.body_iquat[b].astype(np.float64)
        body.inertia = np.maximum(inertia, floor)
        changed = True
    return spec.compile() if changed else model


def _part_color(i: int) -> list[float]:
    h = (i * 0.618034) % 1.0
    r, g, b = (0.5 + 0.45 * math.cos(2 * math.pi * (h + k / 3.0)) for k in range(3))
    return [r, g, b, 1.0]


def _add_bin(
    wb: mujoco.MjsBody,
    b: BinSpec,
    lid: bool = False,
    solref: tuple[float, float] | None = None,
) -> None:
    """The bin's floor and walls; with ``lid``, a lid (a mocap body) that waits below the
    ground, out of everything's way, and is moved onto the rim while a pile is tumbled
    (``scene.tumble``); it is never drawn (gripper group)."""
    sx, sy, sz = b.inner
    w = b.wall
    cx, cy = b.center
    if lid:
        body = wb.add_body(name=f"bin_{b.name}_lid", mocap=True, pos=[cx, cy, LID_PARKED_Z])
        g = body.add_geom(
            name=f"bin_{b.name}_lid",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[sx / 2 + w, sy / 2 + w, w / 2],
            group=GRIPPER_GROUP,
            rgba=[0.55, 0.6, 0.65, 0.2],
        )
        g.contype, g.conaffinity = _BIN, _PART
        g.friction = [b.friction, 0.005, 0.0001]
    boxes = [
        ([cx, cy, -b.floor / 2], [sx / 2 + w, sy / 2 + w, b.floor / 2]),  # top face at z = 0
        ([cx + sx / 2 + w / 2, cy, sz / 2], [w / 2, sy / 2 + w, sz / 2]),
        ([cx - sx / 2 - w / 2, cy, sz / 2], [w / 2, sy / 2 + w, sz / 2]),
        ([cx, cy + sy / 2 + w / 2, sz / 2], [sx / 2, w / 2, sz / 2]),
        ([cx, cy - sy / 2 - w / 2, sz / 2], [sx / 2, w / 2, sz / 2]),
    ]
    for k, (pos, size) in enumerate(boxes):
        g = wb.add_geom(
            name=f"bin_{b.name}_{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=pos,
            size=size,
            rgba=[0.55, 0.6, 0.65, 1.0] if k else [0.45, 0.48, 0.5, 1.0],
        )
        g.contype, g.conaffinity = _BIN, _PART | _GRIPPER
        g.friction = [b.friction, 0.005, 0.0001]
        if solref is not None:
            g.solref = list(solref)


def _add_gripper(spec: mujoco.MjSpec, cfg: CellConfig) -> None:
    gr = cfg.gripper
    hx, hy, hz = gr.home
    mount = spec.worldbody.add_body(name="carriage", pos=[0, 0, 0], gravcomp=1.0)
    mount.sleep = mujoco.mjtSleepPolicy.mjSLEEP_NEVER
    mount.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.01, 0.01, 0.01],
        pos=[0, 0, 0.05],
        contype=0,
        conaffinity=0,
        group=GRIPPER_GROUP,
        mass=0.5,
    )
    (xr, yr, zr) = gr.workspace
    joints = [
        ("arm_x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0], xr, hx),
        ("arm_y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0], yr, hy),
        ("arm_z", mujoco.mjtJoint.mjJNT_SLIDE, [0, 0, 1], (zr[0], zr[1] + 0.1), hz),
        ("arm_yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1], (-2 * math.pi, 2 * math.pi), 0.0),
    ]
    palm_h = 0.02
    wrist = gr.wrist
    if wrist is None:
        for name, jtype, axis, rng, _ in joints:
            j = mount.add_joint(name=name, type=jtype, axis=axis, range=list(rng), limited=True)
            if jtype == mujoco.mjtJoint.mjJNT_SLIDE:
                j.armature, j.damping = 1.0, [300.0, 0, 0]
            else:
                j.armature, j.damping = 0.02, [4.0, 0, 0]
        for name, jtype, *_ in joints:
            slide = jtype == mujoco.mjtJoint.mjJNT_SLIDE
            _position_drive(spec, name, 20000.0 if slide else 60.0, 300.0 if slide else 20.0)
        hand_parent, hand_z = mount, gr.finger_length + palm_h
    else:
        hand_parent = _add_wrist(spec, mount, joints, wrist)
        hand_z = gr.finger_length + palm_h - wrist.pivot

    # hand: palm above the fingers, F/T site at the flange between the arm and the hand
    hand = hand_parent.add_body(name="hand", pos=[0, 0, hand_z], gravcomp=1.0)
    hand.add_site(name="ft_site", pos=[0, 0, 0], size=[0.005, 0, 0], group=GRIPPER_GROUP)
    if wrist is not None or cfg.support is not None:  # the tool centre, for kinematics
        hand.add_site(
            name="tool",
            pos=[0, 0, -(gr.finger_length + palm_h)],
            size=[0.003, 0, 0],
            group=GRIPPER_GROUP,
        )
    _add_jaws(spec, hand, "", gr.grip_force, gr)
    spec.add_sensor(
        name="ft_force",
        type=mujoco.mjtSensor.mjSENS_FORCE,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="ft_site",
    )
    spec.add_sensor(
        name="ft_torque",
        type=mujoco.mjtSensor.mjSENS_TORQUE,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="ft_site",
    )
    if cfg.support is not None:
        _add_support(spec, cfg.support, gr)


def _position_drive(spec: mujoco.MjSpec, joint: str, kp: float, limit: float) -> None:
    """A position servo ``act_<joint>`` of gain ``kp`` whose force (or torque) is limited to
    +-``limit``."""
    a = spec.add_actuator(name=f"act_{joint}", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    a.set_to_position(kp=kp)
    a.forcelimited = True
    a.forcerange = [-limit, limit]


def _add_wrist(
    spec: mujoco.MjSpec, mount: mujoco.MjsBody, joints: list, wrist: WristSpec
) -> mujoco.MjsBody:
    """The main arm's slides on ``mount`` and the wrist J3, J4, yaw below them, pivoting
    ``wrist.pivot`` above the fingertips; returns the body the hand hangs from."""
    for name, jtype, axis, rng, _ in joints[:3]:
        j = mount.add_joint(name=name, type=jtype, axis=axis, range=list(rng), limited=True)
        j.armature, j.damping = 1.0, [300.0, 0, 0]
    parent = mount
    for k, (name, axis, lim) in enumerate(
        (
            ("arm_j3", [1, 0, 0], wrist.j3),
            ("arm_j4", [0, 1, 0], wrist.j4),
            ("arm_yaw", [0, 0, 1], wrist.yaw),
        )
    ):
        body = parent.add_body(name=f"wrist_{k + 3}", pos=[0, 0, wrist.pivot if k == 0 else 0.0])
        body.gravcomp = 1.0
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.012, 0, 0],
            contype=0,
            conaffinity=0,
            group=GRIPPER_GROUP,
            mass=0.05,
        )
        j = body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=axis,
            range=[lim.lower, lim.upper],
            limited=True,
        )
        if name == "arm_yaw":  # as the rigid cell's yaw on its carriage
            j.armature, j.damping = 0.02, [4.0, 0, 0]
        else:
            j.armature, j.damping = wrist.armature, [wrist.damping, 0, 0]
        parent = body
    for name, *_ in joints[:3]:
        _position_drive(spec, name, 20000.0, 300.0)
    for name in ("arm_j3", "arm_j4", "arm_yaw"):
        yaw = name == "arm_yaw"
        _position_drive(spec, name, 60.0 if yaw else wrist.kp, 20.0 if yaw else wrist.torque)
    return parent


def _add_support(spec: mujoco.MjSpec, sup: SupportSpec, gr: GripperSpec) -> None:
    """The support arm: a carriage parked at ``sup.park`` (its joints hold absolute
    positions: each slide's reference is the park coordinate) with a yaw hinge through its
    fingertip centre and a sideways parallel gripper (``arm.SUPPORT_TOOL``)."""
    palm_h = 0.02
    mount = spec.worldbody.add_body(name="sup_carriage", pos=list(sup.park), gravcomp=1.0)
    mount.sleep = mujoco.mjtSleepPolicy.mjSLEEP_NEVER
    mount.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.01, 0.01, 0.01],
        pos=[0.12, 0, 0],
        contype=0,
        conaffinity=0,
        group=GRIPPER_GROUP,
        mass=0.5,
    )
    for (lo, hi), name, axis, ref in zip(
        sup.workspace, ("sup_x", "sup_y", "sup_z"), np.eye(3), sup.park, strict=True
    ):
        j = mount.add_joint(
            name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(axis), range=[lo, hi]
        )
        j.limited, j.ref = True, float(ref)
        j.armature, j.damping = 1.0, [300.0, 0, 0]
    j = mount.add_joint(
        name="sup_yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], range=[-math.pi, math.pi]
    )
    j.limited = True
    j.armature, j.damping = 0.02, [4.0, 0, 0]
    for name in ("sup_x", "sup_y", "sup_z", "sup_yaw"):
        slide = name != "sup_yaw"
        _position_drive(spec, name, sup.kp if slide else 60.0, 300.0 if slide else 20.0)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, SUPPORT_TOOL.ravel())
    hand = mount.add_body(
        name="sup_hand",
        pos=list(SUPPORT_TOOL @ np.array([0.0, 0.0, gr.finger_length + palm_h])),
        quat=list(quat),
        gravcomp=1.0,
    )
    hand.add_site(
        name="sup_tool",
        pos=[0, 0, -(gr.finger_length + palm_h)],
        size=[0.003, 0, 0],
        group=GRIPPER_GROUP,
    )
    _add_jaws(spec, hand, "sup_", sup.grip_force, gr)


def _add_jaws(
    spec: mujoco.MjSpec, hand: mujoco.MjsBody, prefix: str, grip_force: float, gr: GripperSpec
) -> None:
    """A palm and two force-limited fingers on ``hand`` (names prefixed by ``prefix``)."""
    gm = gr.model
    palm_h = 0.02
    palm = hand.add_geom(
        name=f"{prefix}palm",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.5 * gm.footprint + 0.004, 0.012, palm_h / 2],
        pos=[0, 0, -palm_h / 2],
        rgba=[0.2, 0.2, 0.22, 1],
        group=GRIPPER_GROUP,
        mass=0.25,
    )
    palm.contype, palm.conaffinity = _GRIPPER, _PART | _BIN
    half_open = 0.5 * gm.max_opening
    for side, sign in (("a", 1.0), ("b", -1.0)):
        f = hand.add_body(
            name=f"{prefix}finger_{side}",
            gravcomp=1.0,
            pos=[sign * (half_open + 0.5 * gm.finger_thickness), 0, -palm_h - gr.finger_length / 2],
        )
        j = f.add_joint(
            name=f"{prefix}finger_{side}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[-sign, 0, 0],
            range=[0.0, half_open - 0.0005],
            limited=True,
        )
        # heavy damping keeps the closing speed low (about 0.15 m/s at the force limit):
        # a fast finger tunnels through a 6 mm rod in one 2 ms step
        j.damping = [grip_force / 0.15, 0, 0]
        j.armature = 0.05
        j.solref_limit = [0.004, 1.0]
        j.solimp_limit = [0.99, 0.999, 0.001, 0.5, 2.0]
        pad = f.add_geom(
            name=f"{prefix}pad_{side}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.5 * gm.finger_thickness, 0.5 * gm.finger_width, gr.finger_length / 2],
            rgba=[0.8, 0.3, 0.2, 1],
            group=GRIPPER_GROUP,
            mass=0.03,
        )
        pad.contype, pad.conaffinity = _GRIPPER, _PART | _BIN
        pad.condim = gr.pad_condim
        pad.priority = 1
        pad.friction = [gr.pad_friction, gr.pad_torsion, 0.0002]
        pad.solimp = list(gr.pad_solimp)
        pad.solref = list(gr.pad_solref)
        pad.solmix = 1000.0
        a = spec.add_actuator(
            name=f"act_{prefix}finger_{side}",
            target=f"{prefix}finger_{side}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
        )
        driven = not gr.coupled or side == "a"
        a.set_to_position(kp=1500.0 if driven else 0.0)
        a.forcelimited = True
        # coupled: the drive's force splits between the two pads (pad force = u / 2)
        f_max = (2.0 * grip_force if gr.coupled else grip_force) if driven else 1e-9
        a.forcerange = [-f_max, f_max]
        a.ctrllimited = True
        a.ctrlrange = [0.0, half_open + 0.05]
    if gr.coupled:
        couple = spec.add_equality(
            name=f"{prefix}finger_coupling",
            type=mujoco.mjtEq.mjEQ_JOINT,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            name1=f"{prefix}finger_b",
            name2=f"{prefix}finger_a",
        )
        couple.data = np.r_[[0.0, 1.0, 0.0, 0.0, 0.0], np.zeros(len(couple.data) - 5)]
        couple.solref = [0.004, 1.0]


def index_model(model: mujoco.MjModel, cfg: CellConfig, shapes: list[PartModel]) -> ModelIndex:
    def jid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name))

    def aid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name))

    def bid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))

    def eqid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, name))

    n_parts = len(shapes)
    has_rods = any(isinstance(s, HarnessSpec) for s in shapes)
    plastic = rest_plastic(model) if has_rods else np.zeros(0)  # one scratch step
    harnesses = {
        i: index_harness(model, i, s, plastic)
        for i, s in enumerate(shapes)
        if isinstance(s, HarnessSpec)
    }
    part_bodies = [
        harnesses[i].frame_body if i in harnesses else bid(f"part{i}") for i in range(n_parts)
    ]
    part_j = [-1 if i in harnesses else jid(f"part{i}_free") for i in range(n_parts)]
    arm_j = [jid(n) for n in ("arm_x", "arm_y", "arm_z", "arm_yaw")]
    wrist_j = [jid(n) for n in ("arm_j3", "arm_j4")] if cfg.gripper.wrist is not None else []
    fin_j = [jid("finger_a"), jid("finger_b")]
    geom_part = np.full(model.ngeom, -1, dtype=np.int32)
    body_to_part = {b: i for i, b in enumerate(part_bodies) if i not in harnesses}
    for i, h in harnesses.items():
        body_to_part.update({int(b): i for b in h.rigid_bodies})
    for g in range(model.ngeom):
        geom_part[g] = body_to_part.get(int(model.geom_bodyid[g]), -1)
    flex_part = np.full(model.nflex, -1, dtype=np.int32)
    for i, h in harnesses.items():
        flex_part[h.flexes] = i
    fs = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "ft_force"))
    ts = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "ft_torque"))
    hand = bid("hand")
    return ModelIndex(
        part_bodies=part_bodies,
        part_qpos=[int(model.jnt_qposadr[j]) if j >= 0 else -1 for j in part_j],
        part_dofs=[int(model.jnt_dofadr[j]) if j >= 0 else -1 for j in part_j],
        arm_qpos=[int(model.jnt_qposadr[j]) for j in arm_j],
        arm_dofs=[int(model.jnt_dofadr[j]) for j in arm_j],
        finger_qpos=[int(model.jnt_qposadr[j]) for j in fin_j],
        finger_dofs=[int(model.jnt_dofadr[j]) for j in fin_j],
        arm_act=[aid(f"act_{n}") for n in ("arm_x", "arm_y", "arm_z", "arm_yaw")],
        finger_act=[aid("act_finger_a"), aid("act_finger_b")],
        hand_body=hand,
        lifter_mocap=int(model.body_mocapid[bid("lifter")]),
        welds=[-1 if i in harnesses else eqid(f"weld{i}") for i in range(n_parts)],
        holds=[-1 if i in harnesses else eqid(f"hold{i}") for i in range(n_parts)],
        pads=(
            int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pad_a")),
            int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pad_b")),
        ),
        force_adr=int(model.sensor_adr[fs]),
        torque_adr=int(model.sensor_adr[ts]),
        geom_part=geom_part,
        cameras={
            b.name: int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, f"cam_{b.name}"))
            for b in cfg.bins
        },
        hand_mass=float(model.body_subtreemass[hand]),
        fingertip_offset=0.0,
        harnesses=harnesses,
        flex_part=flex_part,
        pinches=[eqid(f"pinch{k}") for k in range(N_PINCH)]
        if harnesses and cfg.gripper.pinch
        else [],
        pinch_weld=eqid("pinch_weld") if harnesses and cfg.gripper.pinch else -1,
        hand_geoms=np.array(
            [g for g in range(model.ngeom) if _below(model, int(model.geom_bodyid[g]), hand)],
            dtype=np.int32,
        ),
        wrist_qpos=[int(model.jnt_qposadr[j]) for j in wrist_j],
        wrist_dofs=[int(model.jnt_dofadr[j]) for j in wrist_j],
        wrist_act=[aid(f"act_{n}") for n in ("arm_j3", "arm_j4")] if wrist_j else [],
        support=_index_support(model, bool(harnesses) and cfg.gripper.pinch)
        if cfg.support is not None
        else None,
    )


def _index_support(model: mujoco.MjModel, pinch: bool) -> SupportIndex:
    def jid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name))

    def aid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name))

    arm = [jid(n) for n in ("sup_x", "sup_y", "sup_z", "sup_yaw")]
    fin = [jid("sup_finger_a"), jid("sup_finger_b")]
    hand = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "sup_hand"))
    return SupportIndex(
        qpos=[int(model.jnt_qposadr[j]) for j in arm],
        dofs=[int(model.jnt_dofadr[j]) for j in arm],
        act=[aid(f"act_{n}") for n in ("sup_x", "sup_y", "sup_z", "sup_yaw")],
        finger_qpos=[int(model.jnt_qposadr[j]) for j in fin],
        finger_dofs=[int(model.jnt_dofadr[j]) for j in fin],
        finger_act=[aid("act_sup_finger_a"), aid("act_sup_finger_b")],
        pads=(
            int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "sup_pad_a")),
            int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "sup_pad_b")),
        ),
        hand_body=hand,
        hand_geoms=np.array(
            [g for g in range(model.ngeom) if _below(model, int(model.geom_bodyid[g]), hand)],
            dtype=np.int32,
        ),
        pinches=[
            int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"sup_pinch{k}"))
            for k in range(2)
        ]
        if pinch
        else [],
    )


def _below(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or one of its descendants."""
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0
