"""MuJoCo model of a wire harness (:class:`~untwine.sim.harness.HarnessSpec`), and its ids.

``add_harness`` writes one harness as an MJCF fragment (one ``flexcomp`` rod
per cable, junction and connector bodies, ``connect`` equalities), parses it
into a child ``MjSpec`` and attaches it to the cell's spec under the prefix
``part{i}_``. The harness is built at rest at a parking spot far outside the
cell (``park_position``), so that its ``qpos`` of zero is a harmless pose;
scene generation moves it rigidly from there (``pose_harness``).

``HarnessIndex`` holds the ids the cell needs: the vertex bodies and slide
DOFs of each cable, the twist DOFs, the rigid bodies (junctions, connectors)
and their free joints, and the flex ids.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from untwine.sim.harness import JUNCTION_MASS, HarnessSpec

CONNECTOR_ROLL_DAMPING = 1e-4  # N m s/rad (and N s/m) on each connector's free joint
CONNECTOR_ARMATURE = 2e-6  # kg m^2 (and kg) added to each of its DOFs
EDGE_SOLREF = (0.004, 1.0)
"""solref of the rods' edge-length equalities. MuJoCo's default (0.02 s) is a soft spring
under load: a lifted harness_120 hung with its trunk stretched from 1.20 to 1.70 m (edges
next to the grasp at +99 %), its lowest connector dragged on the floor and across the
rims; 0.004 s (as the junction and connector ties) leaves 3 % (at most 4 % on one edge)."""


def park_position(i: int) -> np.ndarray:
    """Where part ``i``'s harness rests when the model is built (qpos = 0)."""
    return np.array([6.0 + 2.0 * i, -6.0, 1.0])


def _rest_geometry(
    h: HarnessSpec, variant: int | None = None
) -> tuple[list[np.ndarray], np.ndarray]:
    """The cables' rest polylines centred on their vertex centroid, and that centroid
    (``variant``: a kinked harness's instance, :meth:`HarnessSpec.cables`)."""
    cables = h.cables(variant)
    c = np.vstack(cables).mean(axis=0)
    return [p - c for p in cables], c


def _connector_frames(h: HarnessSpec, cables: list[np.ndarray]) -> list[tuple]:
    """(cable, end vertex, previous vertex, centre, rotation, half-sizes, offset) per connector."""
    out = []
    for e, (c, v, w) in enumerate(h.connector_ends(cables)):
        size = h.connector_size(e)
        t = cables[c][v] - cables[c][w]
        t /= np.linalg.norm(t)
        y = np.cross([0.0, 0.0, 1.0], t)  # level across the cable (t is never vertical:
        y /= np.linalg.norm(y)  # |rise| <= 1)
        R = np.column_stack([t, y, np.cross(t, y)])
        off = h.connector_offset(e)
        out.append((c, v, w, cables[c][v] + off * t, R, size, off))
    return out


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{float(v):.6f}" for v in np.ravel(a))


def harness_xml(
    h: HarnessSpec, origin: np.ndarray, rgba: list[float], group: int, variant: int | None = None
) -> str:
    """One harness as a standalone MJCF model (worldbody only), at rest around ``origin``
    (``variant``: a kinked harness's instance)."""
    cables, _ = _rest_geometry(h, variant)
    cables = [p + origin for p in cables]
    col = _fmt(np.asarray(rgba))
    lines = ["<mujoco>", "<worldbody>"]
    for k, pts in enumerate(cables):
        n = len(pts)
        elems = " ".join(f"{j} {j + 1}" for j in range(n - 1))
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        lines.append(
            f'<flexcomp name="c{k}" type="direct" dim="1" point="{_fmt(pts)}" '
            f'element="{elems}" radius="{h.radius}" mass="{h.linear_density * length:.6f}" '
            f'rgba="{col}" group="{group}">'
        )
        lines.append(
            f'<elasticity young="{h.young}" shear="{h.shear}" damping="{h.damping}"/>'
            f'<edge equality="true" solref="{EDGE_SOLREF[0]} {EDGE_SOLREF[1]}"/>'
            f'<contact selfcollide="auto" friction="{h.cable_friction} 0.005 0.0001" '
            'condim="3" solref="0.005 1" solimp="0.95 0.99 0.001" contype="1" conaffinity="7"/>'
            "</flexcomp>"
        )
    eqs = []

    def junction(name: str, jv: int, ends: tuple[int, int], branch: int) -> None:
        """A junction body at trunk vertex ``jv`` tied to the trunk on either side and to
        the branch's vertices ``ends`` (its first two, or a loop's last two)."""
        p = cables[0][jv]
        b = cables[branch + 1]
        m = JUNCTION_MASS + h.linear_density * float(np.linalg.norm(b[ends[0]] - p))
        lines.append(
            f'<body name="{name}" pos="{_fmt(p)}"><freejoint name="{name}_free"/>'
            f'<geom type="sphere" size="{1.3 * h.radius}" mass="{m:.6f}" rgba="{col}" '
            f'group="{group}" contype="0" conaffinity="0"/></body>'
        )
        for body, q in (
            (f"c0_{jv - 1}", cables[0][jv - 1]),
            (f"c0_{jv + 1}", cables[0][jv + 1]),
            *((f"c{branch + 1}_{v % len(b)}", b[v]) for v in ends),
        ):
            eqs.append(
                f'<connect body1="{name}" body2="{body}" anchor="{_fmt(q - p)}" solref="0.004 1"/>'
            )

    for k, jv in enumerate(h.junctions()):
        junction(f"j{k}", jv, (0, 1), k)
    for k, je in h.loop_ends():  # where a loop rejoins the trunk: a junction as at its start
        junction(f"e{k}", je, (-1, -2), k)
    for e, (c, v, w, centre, R, size, off) in enumerate(_connector_frames(h, cables)):
        lines.append(
            f'<body name="k{e}" pos="{_fmt(centre)}" quat="{_fmt(_quat(R))}">'
            # two connects on its axis leave the box free to roll about the cable (a real
            # connector cannot); armature and damping keep that light roll (3e-7 kg m^2)
            # from spinning up (206 rad/s seen with neither, 205 with damping 2e-5 alone)
            f'<joint name="k{e}_free" type="free" damping="{CONNECTOR_ROLL_DAMPING}" '
            f'armature="{CONNECTOR_ARMATURE}"/>'
            f'<geom type="box" size="{_fmt(np.asarray(size))}" mass="{h.connector_mass}" '
            f'rgba="{col}" group="{group}" friction="{h.connector_friction} 0.005 0.0001" '
            'condim="3" solref="0.005 1" contype="1" conaffinity="7"/></body>'
        )
        spacing = float(np.linalg.norm(cables[c][v] - cables[c][w]))
        for body, x in ((f"c{c}_{v}", -off), (f"c{c}_{w}", -off - spacing)):
            eqs.append(
                f'<connect body1="k{e}" body2="{body}" anchor="{x:.6f} 0 0" solref="0.004 1"/>'
            )
    lines.append("</worldbody>")
    lines.append("<equality>" + "".join(eqs) + "</equality>")
    lines.append("</mujoco>")
    return "\n".join(lines)


def add_harness(spec: mujoco.MjSpec, i: int, h: HarnessSpec, rgba: list[float], group: int) -> None:
    """Attach harness ``h`` as part ``i`` (prefix ``part{i}_``) to ``spec``; a kinked
    harness is bent as its variant ``i``."""
    child = mujoco.MjSpec.from_string(harness_xml(h, park_position(i), rgba, group, variant=i))
    frame = spec.worldbody.add_frame()
    spec.attach(child, frame=frame, prefix=f"part{i}_")


@dataclass
class HarnessIndex:
    """Ids of one harness in the compiled model."""

    spec: HarnessSpec
    cable_bodies: list[np.ndarray]  # vertex body ids per cable
    vert_qpos: np.ndarray  # (V,) first of the three slide joints' qpos, all cables in order
    vert_dofs: np.ndarray  # (V,) first of the three slide dofs
    twist_qpos: np.ndarray
    twist_dofs: np.ndarray
    rigid_bodies: np.ndarray  # junctions (loops' far ends after them), then connectors
    rigid_qpos: np.ndarray  # free joint qpos address of each
    rigid_dofs: np.ndarray
    flexes: np.ndarray
    rest_vert: np.ndarray  # (V, 3) vertex positions at qpos = 0 (world)
    rest_rigid_pos: np.ndarray  # (B, 3)
    rest_rigid_quat: np.ndarray  # (B, 4)
    centre: np.ndarray  # rest centroid of the vertices (world)
    rest_plastic: list[np.ndarray]  # per cable: MuJoCo's rod frames in the rest pose

    def linear_dofs(self) -> np.ndarray:
        v = (self.vert_dofs[:, None] + np.arange(3)[None, :]).ravel()
        r = (self.rigid_dofs[:, None] + np.arange(3)[None, :]).ravel()
        return np.concatenate([v, r])

    @property
    def frame_body(self) -> int:
        """The trunk's middle vertex body: the harness's reference point."""
        b = self.cable_bodies[0]
        return int(b[len(b) // 2])


def rest_plastic(model: mujoco.MjModel) -> np.ndarray:
    """``mjData.plastic`` as MuJoCo first fills it with every part in its rest pose: per
    edge of each rod its tangent and first director, then the reference twists. MuJoCo
    derives a rod's rest curvature in the frames it starts from the rest pose; a posed
    harness must start from those frames rotated with it (``pose_harness``)."""
    scratch = mujoco.MjData(model)
    mujoco.mj_step(model, scratch)
    return scratch.plastic.copy()


def index_harness(
    model: mujoco.MjModel, i: int, h: HarnessSpec, plastic: np.ndarray
) -> HarnessIndex:
    """Ids of harness ``i``; ``plastic`` from :func:`rest_plastic`."""
    pre = f"part{i}_"

    def oid(kind: mujoco.mjtObj, name: str) -> int:
        k = int(mujoco.mj_name2id(model, kind, pre + name))
        if k < 0:
            raise KeyError(pre + name)
        return k

    n_cables = 1 + len(h.branches)
    flexes = np.array([oid(mujoco.mjtObj.mjOBJ_FLEX, f"c{k}") for k in range(n_cables)])
    cable_bodies, vq, vd = [], [], []
    for f in flexes:
        a, n = int(model.flex_vertadr[f]), int(model.flex_vertnum[f])
        bodies = model.flex_vertbodyid[a : a + n].astype(np.int64)
        cable_bodies.append(bodies)
        for b in bodies:
            j = int(model.body_jntadr[b])
            vq.append(int(model.jnt_qposadr[j]))
            vd.append(int(model.jnt_dofadr[j]))
    tq, td = [], []
    for k in range(n_cables):
        n_edges = len(cable_bodies[k]) - 1
        names = [f"c{k}_twist_{e}" for e in range(n_edges - 1)] + [f"c{k}_twist"]
        for nm in names:
            j = oid(mujoco.mjtObj.mjOBJ_JOINT, nm)
            tq.append(int(model.jnt_qposadr[j]))
            td.append(int(model.jnt_dofadr[j]))
    rigid = (
        [f"j{k}" for k in range(len(h.branches))]
        + [f"e{k}" for k, _ in h.loop_ends()]
        + [f"k{e}" for e in range(h.n_connectors)]
    )
    rb = np.array([oid(mujoco.mjtObj.mjOBJ_BODY, n) for n in rigid])
    rj = [int(model.body_jntadr[b]) for b in rb]
    vert_bodies = np.concatenate(cable_bodies)
    rest_vert = model.body_pos[vert_bodies].copy()
    return HarnessIndex(
        spec=h,
        cable_bodies=cable_bodies,
        vert_qpos=np.array(vq),
        vert_dofs=np.array(vd),
        twist_qpos=np.array(tq),
        twist_dofs=np.array(td),
        rigid_bodies=rb,
        rigid_qpos=np.array([int(model.jnt_qposadr[j]) for j in rj]),
        rigid_dofs=np.array([int(model.jnt_dofadr[j]) for j in rj]),
        flexes=flexes,
        rest_vert=rest_vert,
        rest_rigid_pos=model.body_pos[rb].copy(),
        rest_rigid_quat=model.body_quat[rb].copy(),
        centre=rest_vert.mean(axis=0),
        rest_plastic=[
            plastic[a : a + 7 * n - 1].copy()
            for a, n in zip(model.flex_plasticadr[flexes], model.flex_edgenum[flexes], strict=True)
        ],
    )


def tune_twist(model: mujoco.MjModel, hi: HarnessIndex) -> None:
    """Damping and friction loss on every twist DOF (undamped twists let rods roll apart)."""
    model.dof_damping[hi.twist_dofs] = hi.spec.twist_damping
    model.dof_frictionloss[hi.twist_dofs] = hi.spec.twist_frictionloss


def vertex_positions(data: mujoco.MjData, hi: HarnessIndex) -> list[np.ndarray]:
    """World positions of each cable's vertices, (n_k, 3) float64."""
    return [data.xpos[b].copy() for b in hi.cable_bodies]


def pose_harness(
    model: mujoco.MjModel, data: mujoco.MjData, hi: HarnessIndex, pos: np.ndarray, R: np.ndarray
) -> None:
    """Move harness ``hi`` rigidly to its rest shape rotated by ``R`` about its centroid, the
    centroid at ``pos``; at rest, untwisted, torsion frames rotated with it."""
    R = np.asarray(R, dtype=np.float64)
    new_vert = (hi.rest_vert - hi.centre) @ R.T + pos
    disp = new_vert - hi.rest_vert
    for k in range(3):
        data.qpos[hi.vert_qpos + k] = disp[:, k]
        data.qvel[hi.vert_dofs + k] = 0.0
    data.qpos[hi.twist_qpos] = 0.0
    data.qvel[hi.twist_dofs] = 0.0
    qR = _quat(R)
    for b in range(len(hi.rigid_bodies)):
        a = int(hi.rigid_qpos[b])
        data.qpos[a : a + 3] = (hi.rest_rigid_pos[b] - hi.centre) @ R.T + pos
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, qR, hi.rest_rigid_quat[b])
        data.qpos[a + 3 : a + 7] = q / np.linalg.norm(q)
        v = int(hi.rigid_dofs[b])
        data.qvel[v : v + 6] = 0.0
    # the rods' frames, rotated with the shape. Zeros would make MuJoCo start them afresh
    # from the new pose, by a rule that is not rotation-equivariant off the horizontal: a
    # harness that climbs out of its plane (``rise``) then moved 2.5 cm in 0.5 s without
    # gravity, its rest curvature read in turned frames
    for f, rest in zip(hi.flexes, hi.rest_plastic, strict=True):
        a = int(model.flex_plasticadr[f])
        n_edges = int(model.flex_edgenum[f])
        frames = rest[: 6 * n_edges].reshape(2 * n_edges, 3) @ R.T
        data.plastic[a : a + 6 * n_edges] = frames.ravel()
        data.plastic[a + 6 * n_edges : a + 7 * n_edges - 1] = rest[6 * n_edges :]
