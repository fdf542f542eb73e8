"""Trials on saved harness piles: one action at one grasp on a restored pile.

Shared by the actions bench (``untwine bench --task actions``, table 4.1) and
the harness collector (``untwine collect --task harness``, ASPNet's data), so
that both generate, save and restore piles, run an action and record what
happened in one way:

* :class:`PileSpec`: one pile (shape, index, seed, harness count, the actions
  to try, the folder of its state and log);
* :func:`open_pile`: the pile's state file, generated and saved first when
  there is none (``untwine sim --save-pile``'s format), loaded into a fresh cell,
  so a rerun repeats the first run exactly;
* :func:`attempt`: one action at a grasp on the restored pile, as one JSON-ready
  record (success is exactly one harness in the goal bin; where every harness
  went, modelled time, peak wrist force; a physics failure makes it invalid),
  with an optional strip of side-view frames;
* :class:`PileRun`: the plan of a run over piles (configuration, work, finished);
* :func:`read_log` / :func:`write_log`: a pile's JSON-lines log, rewritten whole
  and atomically after every trial (a kill loses at most the trial in flight).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from untwine.cell import HARNESS_ACTIONS, Action
from untwine.errors import PhysicsError, UntwineError
from untwine.files import atomic_write

ACTIONS_LOG_FORMAT = "untwine-actions-1"
"""The ``format`` of a table 4.1 run's ``config.json`` (``untwine bench --task actions``)."""
DEFAULT_HARNESSES = (10, 15)
"""Harnesses per pile (thesis 4.4.2: 10-15 in the bin), the count drawn from the seed."""
FRAMES_PER_ACTION = 6
FRAME_SIZE = (240, 320)  # height, width of one frame of a picture strip


@dataclass
class PileRun:
    """A run over piles (the actions bench, the harness collector): its resolved
    configuration (with ``out``), the units of work (each with a ``key``) and the finished
    ones by key, as :func:`untwine.runs.execute` works a plan."""

    config: dict[str, Any]
    specs: list[Any]
    episodes: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Finished units by key (what the worker returned, or what the logs hold)."""

    @property
    def missing(self) -> list[Any]:
        return [s for s in self.specs if s.key not in self.episodes]

    @property
    def out(self) -> Path:
        return Path(self.config["out"])


@dataclass(frozen=True)
class PileSpec:
    """One unit of work: one pile of ``count`` harnesses of ``shape``, every action on it."""

    shape: str
    index: int
    seed: int
    count: int
    actions: tuple[str, ...]
    policy: str
    folder: str
    """Where the pile's state and log go (``OUT/piles``)."""
    frames: str | None = None
    """Folder for a picture strip of each action on this pile, or None."""

    @property
    def key(self) -> str:
        return f"{self.shape}|{self.index}"

    @property
    def name(self) -> str:
        return f"{Path(self.shape).stem}-{self.index:03d}"

    @property
    def parts(self) -> list[str]:
        return [f"{self.shape}:{self.count}"]

    @property
    def pile_path(self) -> Path:
        return Path(self.folder) / f"{self.name}.npz"

    @property
    def log_path(self) -> Path:
        return Path(self.folder) / f"{self.name}.jsonl"

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["actions"] = list(self.actions)
        return d


def parse_actions(text: str | None) -> tuple[str, ...]:
    """``--actions a_dl,a_tfs``: known names, in table 4.1's order, no duplicates."""
    if text is None:
        return tuple(HARNESS_ACTIONS)
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise UntwineError("--actions is empty; known: " + ", ".join(HARNESS_ACTIONS))
    for n in names:
        if n not in HARNESS_ACTIONS:
            raise UntwineError(f"unknown action {n!r}; known: {', '.join(HARNESS_ACTIONS)}")
    return tuple(k for k in HARNESS_ACTIONS if k in names)


def parse_harnesses(text: str | None) -> tuple[int, int]:
    """``--harnesses 12`` or ``--harnesses 10-15``: harnesses per pile (1..60)."""
    if text is None:
        return DEFAULT_HARNESSES
    lo_s, sep, hi_s = str(text).partition("-")
    try:
        lo = int(lo_s)
        hi = int(hi_s) if sep else lo
    except ValueError:
        raise UntwineError(f"--harnesses wants N or MIN-MAX, got {text!r}") from None
    if not 1 <= lo <= hi <= 60:
        raise UntwineError(f"--harnesses must be within 1..60 with MIN <= MAX, got {text!r}")
    return lo, hi


def pile_count(seed: int, harnesses: tuple[int, int]) -> int:
    """The harness count of the pile whose bin seed is ``seed`` (drawn from it)."""
    lo, hi = harnesses
    return int(np.random.default_rng([int(seed), 41]).integers(lo, hi + 1))


def read_log(path: Path) -> list[dict[str, Any]] | None:
    """The records of a pile's log (header first), or None when there is none yet."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UntwineError(f"cannot read the pile log {path}: {exc}") from None
    records = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            raise UntwineError(
                f"{path}: line {n} is not JSON (delete the file to run that pile again)"
            ) from None
        if not isinstance(r, dict) or r.get("type") not in ("pile", "attempt"):
            raise UntwineError(f"{path}: line {n} is not a record of an actions run")
        records.append(r)
    if not records or records[0]["type"] != "pile":
        raise UntwineError(f"{path}: does not start with the pile's header")
    return records


def write_log(path: Path, records: list[dict[str, Any]]) -> None:
    """The whole log, atomically (the old one or the new one, never a torn line)."""
    with atomic_write(path) as tmp:
        tmp.write_text("".join(json.dumps(r, allow_nan=False) + "\n" for r in records))


# ------------------------------------------------------------------ pile files
def open_pile(spec: PileSpec) -> tuple[Any, np.ndarray, dict[str, Any]]:
    """(cell, state, facts): the pile of ``spec`` loaded from its file, generated and saved
    first when there is none.

    The actions always run in a fresh cell that loaded the saved state (never in the
    cell that generated it), so a rerun on the saved pile repeats the first run exactly.
    """
    from untwine.sim import SimCell
    from untwine.sim.piles import read_pile, write_pile

    facts: dict[str, Any] = {"generated": False}
    if not spec.pile_path.exists():
        t0, c0 = time.perf_counter(), time.process_time()
        maker = SimCell()
        try:
            maker.reset(spec.parts, seed=spec.seed)
            write_pile(spec.pile_path, maker.get_state(), spec.parts, spec.seed, maker.model)
        finally:
            maker.close()
        facts.update(
            generated=True,
            generate_wall_s=time.perf_counter() - t0,
            generate_cpu_s=time.process_time() - c0,
        )
    pile = read_pile(spec.pile_path)
    if pile.parts != spec.parts or pile.seed != spec.seed:
        raise UntwineError(
            f"{spec.pile_path} holds {pile.parts} of seed {pile.seed}, not "
            f"{spec.parts} of seed {spec.seed}: delete it or choose another --out"
        )
    cell = SimCell()
    cell.reset_empty(spec.parts)
    pile.check_model(cell.model)
    cell.set_state(pile.state)
    return cell, pile.state, facts


def attempt(
    cell: Any, state: np.ndarray, grasp: Action, kind: str, spec: PileSpec
) -> dict[str, Any]:
    """One action at the grasp on the restored pile; a physics failure makes it invalid."""
    spec_a = HARNESS_ACTIONS[kind]
    rec: dict[str, Any] = {
        "type": "attempt",
        "action": kind,
        "complexity": spec_a.complexity,
        "valid": True,
        "error": None,
    }
    cell.set_state(state)
    strip = _FrameGrabber(cell) if spec.frames else None
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        out = cell.execute(dataclasses.replace(grasp, kind=kind))
    except PhysicsError as exc:
        rec.update(valid=False, error=f"physics: {exc}")
        out = None
    finally:
        rec["wall_s"] = time.perf_counter() - t0
        rec["cpu_s"] = time.process_time() - c0
        if strip is not None:
            strip.detach()
    if out is not None and not out.valid:
        rec.update(valid=False, error="physics: the simulation became invalid")
    if out is not None and rec["valid"]:
        where: dict[str, list[int]] = {"goal": [], "main": [], "buffer": [], "outside": []}
        for i, loc in sorted(out.destinations.items()):
            where.setdefault(loc, []).append(int(i))
        fz = out.force[:, 3] if len(out.force) else np.zeros(0, np.float32)
        lifted = out.info.get("fz_lifted")
        rec.update(
            success=len(where["goal"]) == 1,
            goal=where["goal"],
            main=where["main"],
            outside=where["outside"] + where["buffer"],
            moved=[int(i) for i in out.moved],
            modelled_s=float(out.duration_s),
            peak_fz=float(fz.max()) if len(fz) else None,
            fz_lifted=_finite(lifted),
            jaws=[int(i) for i in out.info.get("pinch_tied", [])],
            spilled={
                on: sorted(int(i) for i, w in out.info.get("spilled", {}).items() if w == on)
                for on in ("floor", "rim")
            },
        )
    if strip is not None and spec.frames:
        try:
            strip.save(Path(spec.frames) / f"{spec.name}-{kind}.png", kind)
        except (UntwineError, OSError) as exc:
            rec["picture_error"] = str(exc)
    return rec


def _finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


class _FrameGrabber:
    """Side-view frames of one action: the simulator state is kept about every 0.1 s of
    simulated time (a copy of a vector), and only the frames of the strip are rendered."""

    def __init__(self, cell: Any) -> None:
        self.cell = cell
        self.states: list[np.ndarray] = []
        self.calls, self.stride = 0, 1
        self.every = cell.frame_every
        cell.frame_every = max(1, int(round(0.1 / cell.model.opt.timestep)))
        cell.frame_callback = self.grab
        self.states.append(cell.get_state())

    def grab(self, cell: Any) -> None:
        if self.calls % self.stride == 0:
            self.states.append(cell.get_state())
        self.calls += 1
        if len(self.states) >= 64:  # a long action: keep every other one, half as often
            self.states, self.stride = self.states[::2], 2 * self.stride

    def detach(self) -> None:
        self.states.append(self.cell.get_state())
        self.cell.frame_callback = None
        self.cell.frame_every = self.every

    def _render(self, picks: list[int]) -> list[np.ndarray]:
        import mujoco

        m = self.cell.model
        d = mujoco.MjData(m)
        option = mujoco.MjvOption()
        option.geomgroup[:] = 1  # the gripper too (hidden from the depth camera)
        option.sitegroup[:] = 0
        camera = mujoco.MjvCamera()
        b, g = self.cell.cfg.bin("main"), self.cell.cfg.bin("goal")
        # from the side of the row of bins: the main bin, the helix above it, the goal bin
        camera.lookat[:] = ((b.center[0] + g.center[0]) / 2, (b.center[1] + g.center[1]) / 2, 0.3)
        camera.distance = 1.55
        camera.azimuth = 0.0
        camera.elevation = -22.0
        frames = []
        with mujoco.Renderer(m, *FRAME_SIZE) as renderer:
            for k in picks:
                mujoco.mj_setState(m, d, self.states[k], mujoco.mjtState.mjSTATE_INTEGRATION)
                mujoco.mj_forward(m, d)
                renderer.update_scene(d, camera=camera, scene_option=option)
                frames.append(renderer.render().copy())
        return frames

    def save(self, path: Path, title: str) -> None:
        from PIL import Image, ImageDraw

        if not self.states:
            return
        n = len(self.states)
        picks = sorted(set(np.linspace(0, n - 1, FRAMES_PER_ACTION).round().astype(int)))
        frames = self._render([int(k) for k in picks])
        h, w = FRAME_SIZE
        gap = 4
        strip = np.full((h, len(frames) * (w + gap) - gap, 3), 255, np.uint8)
        for j, f in enumerate(frames):
            strip[:, j * (w + gap) : j * (w + gap) + w] = f
        img = Image.fromarray(strip)
        ImageDraw.Draw(img).text((6, 4), title, fill=(255, 255, 255))
        with atomic_write(path) as tmp:
            img.save(tmp, format="PNG")
