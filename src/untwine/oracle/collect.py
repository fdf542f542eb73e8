"""Self-supervised data collection with the supervisor (Algorithm 1, thesis 3.4.2, fig. 3.7).

One *episode* is one drop of ``n_parts`` parts of one shape into the main bin,
worked by the ``oracle`` policy until the bin is empty, or five consecutive
attempts take nothing out, or ``max_attempts`` attempts. Every attempt is
labelled from what left the main bin:

* one part out after a pick -> a PickNet sample: PickMap = that part's mask,
  SepMap = 0;
* several parts out -> a PickNet sample: SepMap = the target's mask, PickMap = 0;
* one part out after a pull -> a PickNet sample (SepMap = the target's mask)
  and a PullNet sample: the height map rotated so that the pull points right
  (+u) and a 2-D Gaussian at the pull point;
* nothing out -> no sample.

Every PickNet sample also carries *scene labels* (``pick_scene``), dense maps
of the whole bin from the supervisor's full state rather than from the one
attempt: when RecogTangle finds liftable parts (rules a, b), PickMap = the
masks of all of them (less the target when its lift brought others out) and
SepMap = 0; when every part is tangled (rules c, d), SepMap = the masks of the
least buried parts (fewest ``-1`` crossings, the ones a drop or pull should
take) and PickMap = 0. One attempt thus teaches every part in view, and the
maps keep the meaning the pd / pdp rule needs (PickMap's maximum beats
SepMap's exactly when there is a part to pick).

Samples hold the height map of the bin crop the policy saw (metres above the
floor, float32, missing pixels as 0) padded to a square and resized to
``size x size``, with its pixel size; masks are uint8 0/1, PullMaps float16.

On disk (see :mod:`untwine.oracle.dataset`): one compressed npz shard per
episode, written under a temporary name and renamed when complete, and a
``manifest.json`` rewritten atomically after every finished episode.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import traceback
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from untwine.errors import PhysicsError, UntwineError
from untwine.files import atomic_write

MAX_IDLE = 5
"""Re-drop after this many consecutive attempts that take nothing out (Algorithm 1)."""
PICK, SEP = 0, 1
LABELS = ("pick", "sep", "pull")


@dataclass(frozen=True)
class CollectSpec:
    """One episode of data collection; everything a worker needs to run and store it."""

    shape: str
    episode: int
    seed: int
    n_parts: int
    max_attempts: int
    out: str
    size: int = 256
    lift: str = "gripper"
    sigma: float = 0.006
    """Standard deviation of the PullMap Gaussian, metres."""
    supervisor: str = "oracle"
    """The full-state policy that acts: ``oracle`` (thesis rules) or ``oracle_pull``
    (pulls whenever every part is tangled: more PullNet samples)."""

    @property
    def key(self) -> str:
        return f"{self.shape}|{self.episode}"

    @property
    def shard(self) -> str:
        return shard_name(self.shape, self.episode)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def shard_name(shape: str, episode: int) -> str:
    """``<shape>-<episode>.npz``; part files add a hash of their path (no collisions)."""
    stem = Path(shape).stem if shape.endswith(".json") else shape
    stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in stem)
    if shape.endswith(".json") or stem != shape:
        stem = f"{stem}-{zlib.crc32(shape.encode()):08x}"
    return f"{stem}-{int(episode):05d}.npz"


# ------------------------------------------------------------------ images
@dataclass(frozen=True)
class Framing:
    """How a crop of ``(h, w)`` pixels becomes a ``size``-square sample: pad, then scale."""

    pad_x: int
    pad_y: int
    side: int
    size: int

    @classmethod
    def of(cls, shape: tuple[int, int], size: int) -> Framing:
        h, w = shape
        side = max(h, w)
        return cls((side - w) // 2, (side - h) // 2, side, size)

    @property
    def scale(self) -> float:
        return self.size / self.side

    def point(self, u: float, v: float) -> tuple[float, float]:
        """A crop pixel centre in sample pixels."""
        s = self.scale
        return ((u + self.pad_x + 0.5) * s - 0.5, (v + self.pad_y + 0.5) * s - 0.5)

    def _pad(self, a: np.ndarray, value: float) -> np.ndarray:
        h, w = a.shape
        out = np.full((self.side, self.side), value, dtype=a.dtype)
        out[self.pad_y : self.pad_y + h, self.pad_x : self.pad_x + w] = a
        return out

    def heights(self, data: np.ndarray) -> np.ndarray:
        sq = self._pad(np.nan_to_num(data.astype(np.float32), nan=0.0), 0.0)
        interp = cv2.INTER_AREA if self.size < self.side else cv2.INTER_LINEAR
        return cv2.resize(sq, (self.size, self.size), interpolation=interp).astype(np.float32)

    def mask(self, m: np.ndarray) -> np.ndarray:
        sq = self._pad(m.astype(np.uint8), 0)
        return cv2.resize(sq, (self.size, self.size), interpolation=cv2.INTER_NEAREST)


def image_direction(hmap: Any, u: float, v: float, angle: float) -> tuple[float, float]:
    """The unit pixel direction (du, dv) of the world direction ``angle`` (radians from +x)."""
    h = 0.0
    p0 = np.asarray(hmap.grasp_to_world(u, v, h), np.float64)[:2]
    pu = np.asarray(hmap.grasp_to_world(u + 1.0, v, h), np.float64)[:2] - p0
    pv = np.asarray(hmap.grasp_to_world(u, v + 1.0, h), np.float64)[:2] - p0
    jac = np.stack([pu, pv], axis=1)  # world delta = jac @ pixel delta
    d = np.linalg.solve(jac, np.array([math.cos(angle), math.sin(angle)]))
    return tuple((d / np.linalg.norm(d)).tolist())  # type: ignore[return-value]


def rotation_to_right(direction: tuple[float, float], size: int) -> np.ndarray:
    """The 2x3 affine map of sample pixels that turns ``direction`` to +u about the centre."""
    c, s = direction
    rot = np.array([[c, s], [-s, c]], dtype=np.float64)
    centre = np.array([(size - 1) / 2.0, (size - 1) / 2.0])
    return np.hstack([rot, (centre - rot @ centre)[:, None]])


def gaussian_map(size: int, u: float, v: float, sigma_px: float) -> np.ndarray:
    """A 2-D Gaussian with peak 1 at pixel (u, v), float16."""
    x = np.arange(size, dtype=np.float32)
    gx = np.exp(-0.5 * ((x - u) / sigma_px) ** 2)
    gy = np.exp(-0.5 * ((x - v) / sigma_px) ** 2)
    return np.outer(gy, gx).astype(np.float16)


# ----------------------------------------------------------------- episodes
class _Samples:
    def __init__(self, size: int) -> None:
        self.size = size
        self.pick: dict[str, list] = {
            k: []
            for k in ("depth", "maps", "scene", "pixel_size", "attempt", "part", "label", "n_out")
        }
        self.pull: dict[str, list] = {
            k: []
            for k in (
                "depth",
                "map",
                "point",
                "angle",
                "image_angle",
                "pixel_size",
                "attempt",
                "part",
            )
        }

    def arrays(self) -> dict[str, np.ndarray]:
        s = self.size
        out: dict[str, np.ndarray] = {}
        p, q = self.pick, self.pull
        out["pick_depth"] = np.array(p["depth"], np.float32).reshape(-1, s, s)
        out["pick_maps"] = np.array(p["maps"], np.uint8).reshape(-1, 2, s, s)
        out["pick_scene"] = np.array(p["scene"], np.uint8).reshape(-1, 2, s, s)
        out["pick_pixel_size"] = np.array(p["pixel_size"], np.float32)
        out["pick_attempt"] = np.array(p["attempt"], np.int32)
        out["pick_part"] = np.array(p["part"], np.int32)
        out["pick_label"] = np.array(p["label"], np.uint8)
        out["pick_n_out"] = np.array(p["n_out"], np.int32)
        out["pull_depth"] = np.array(q["depth"], np.float32).reshape(-1, s, s)
        out["pull_map"] = np.array(q["map"], np.float16).reshape(-1, s, s)
        out["pull_point"] = np.array(q["point"], np.float32).reshape(-1, 2)
        out["pull_angle"] = np.array(q["angle"], np.float32)
        out["pull_image_angle"] = np.array(q["image_angle"], np.float32)
        out["pull_pixel_size"] = np.array(q["pixel_size"], np.float32)
        out["pull_attempt"] = np.array(q["attempt"], np.int32)
        out["pull_part"] = np.array(q["part"], np.int32)
        return out

    def counts(self) -> dict[str, int]:
        labels = self.pick["label"]
        return {
            "pick": int(sum(1 for x in labels if x == PICK)),
            "sep": int(sum(1 for x in labels if x == SEP)),
            "pull": len(self.pull["depth"]),
        }


def _target_of(decision: Any, obs: Any) -> int:
    t = decision.info.get("target")
    if t is not None:
        return int(t)
    g = decision.grasp
    if g is not None and obs.mask is not None:
        v = min(max(int(round(g.v)), 0), obs.mask.shape[0] - 1)
        u = min(max(int(round(g.u)), 0), obs.mask.shape[1] - 1)
        return int(obs.mask[v, u])
    return -1


def scene_parts(plan: dict[str, Any] | None, target: int, moved: list[int]) -> tuple[list, list]:
    """The parts of the scene labels: (PickMap parts, SepMap parts) of one observed bin.

    ``plan`` is the supervisor's plan (:meth:`Plan.to_dict`); without one there
    are no scene labels. A liftable target whose lift brought others out was not
    free after all (the projection missed a hook): it leaves PickMap.
    """
    if not plan or plan.get("rule") is None or not plan.get("candidates"):
        return [], []
    cands = [int(c) for c in plan["candidates"]]
    if plan["rule"] in ("a", "b"):
        return [c for c in cands if not (c == target and len(moved) > 1)], []
    minus = {int(k): int(v) for k, v in (plan.get("vertical") or {}).get("minus", {}).items()}
    least = min(minus.get(c, 0) for c in cands)
    return [], [c for c in cands if minus.get(c, 0) == least]


def label_attempt(
    samples: _Samples,
    spec: CollectSpec,
    index: int,
    obs: Any,
    decision: Any,
    action: Any,
    moved: list[int],
) -> list[str]:
    """Add the samples of one attempt (Algorithm 1, lines 7-13); returns their labels."""
    if not moved or obs.mask is None or decision.height_map is None:
        return []
    hmap = decision.height_map
    framing = Framing.of(hmap.shape, spec.size)
    depth = framing.heights(hmap.data)
    ps = float(hmap.pixel_size) / framing.scale
    target = _target_of(decision, obs)
    labels: list[str] = []
    zero = np.zeros((spec.size, spec.size), np.uint8)
    if len(moved) == 1 and action.kind == "pick":
        part, label = int(moved[0]), PICK
        maps = np.stack([framing.mask(obs.mask == part), zero])
    else:
        part, label = target, SEP
        maps = np.stack([zero, framing.mask(obs.mask == part)])
    samples.pick["depth"].append(depth)
    samples.pick["maps"].append(maps)
    pick_parts, sep_parts = scene_parts(decision.info.get("plan"), target, moved)
    samples.pick["scene"].append(
        np.stack(
            [
                framing.mask(np.isin(obs.mask, pick_parts)),
                framing.mask(np.isin(obs.mask, sep_parts)),
            ]
        )
    )
    samples.pick["pixel_size"].append(ps)
    samples.pick["attempt"].append(index)
    samples.pick["part"].append(part)
    samples.pick["label"].append(label)
    samples.pick["n_out"].append(len(moved))
    labels.append(LABELS[label])
    if len(moved) == 1 and action.kind == "pull" and decision.grasp is not None:
        g = decision.grasp
        du, dv = image_direction(hmap, g.u, g.v, action.pull_angle)
        m = rotation_to_right((du, dv), spec.size)
        rotated = cv2.warpAffine(
            depth, m, (spec.size, spec.size), flags=cv2.INTER_LINEAR, borderValue=0.0
        )
        pu, pv = framing.point(g.u, g.v)
        ru, rv = m @ np.array([pu, pv, 1.0])
        q = samples.pull
        q["depth"].append(rotated.astype(np.float32))
        q["map"].append(gaussian_map(spec.size, float(ru), float(rv), spec.sigma / ps))
        q["point"].append((float(ru), float(rv)))
        q["angle"].append(float(action.pull_angle))
        q["image_angle"].append(math.atan2(-dv, du))
        q["pixel_size"].append(ps)
        q["attempt"].append(index)
        q["part"].append(target)
        labels.append("pull")
    return labels


def collect_episode(spec: CollectSpec) -> dict[str, Any]:
    """Run one episode, write its shard atomically; returns the episode's summary.

    A physics failure ends the episode: the samples labelled before it are
    kept (they came from valid states), and the summary says what happened.
    """
    from untwine.policies import make_policy
    from untwine.sim import SimCell
    from untwine.sim.bins import observe_bin

    t_start = time.perf_counter()
    timing = dict.fromkeys(("reset", "observe", "decide", "execute", "label", "write"), 0.0)
    samples = _Samples(spec.size)
    log: list[dict[str, Any]] = []
    error: str | None = None
    valid = True
    parts_at_start = 0
    cell = None
    try:
        t0 = time.perf_counter()
        policy = make_policy(spec.supervisor, seed=spec.seed)
        policy.reset(spec.seed)
        cell = SimCell()
        cell.reset([f"{spec.shape}:{spec.n_parts}"], seed=spec.seed)
        parts_at_start = cell.part_locations().count("main")
        timing["reset"] += time.perf_counter() - t0
        idle = 0
        for index in range(spec.max_attempts):
            if cell.part_locations().count("main") == 0 or idle >= MAX_IDLE:
                break
            t0 = time.perf_counter()
            obs = observe_bin(cell, "main")
            t1 = time.perf_counter()
            action = policy.act(obs, cell)
            decision = policy.last
            t2 = time.perf_counter()
            timing["observe"] += t1 - t0
            timing["decide"] += t2 - t1
            if action is None:
                log.append({"attempt": index, "kind": None, "moved": []})
                break  # nothing to do in this bin: re-drop
            if action.kind == "pick" and spec.lift == "weld":
                action = dataclasses.replace(action, lift="weld")
            outcome = cell.execute(action)
            t3 = time.perf_counter()
            timing["execute"] += t3 - t2
            if not outcome.valid:
                raise PhysicsError("physics became invalid during the attempt")
            moved = [int(i) for i in outcome.moved]
            labels = label_attempt(samples, spec, index, obs, decision, action, moved)
            timing["label"] += time.perf_counter() - t3
            policy.observe_outcome(outcome)
            idle = 0 if moved else idle + 1
            log.append(
                {
                    "attempt": index,
                    "kind": action.kind,
                    "rule": decision.info.get("rule"),
                    "target": decision.info.get("target"),
                    "fallback": decision.info.get("fallback"),
                    "moved": moved,
                    "transported": [int(i) for i in outcome.transported],
                    "labels": labels,
                }
            )
    except PhysicsError as exc:
        valid, error = False, f"physics: {exc}"
    except UntwineError as exc:
        valid, error = False, str(exc)
    except Exception as exc:  # a bug: keep the collection going, keep the evidence
        valid, error = False, f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
    finally:
        if cell is not None:
            cell.close()
    summary: dict[str, Any] = {
        "key": spec.key,
        "shard": spec.shard,
        "spec": spec.to_dict(),
        "counts": samples.counts(),
        "attempts": len(log),
        "parts_at_start": parts_at_start,
        "valid": valid,
        "error": error,
        "log": log,
    }
    t0 = time.perf_counter()
    try:
        write_shard(Path(spec.out) / spec.shard, samples.arrays(), summary)
    except OSError as exc:
        summary["valid"] = False
        summary["error"] = f"cannot write shard: {exc}"
        summary["shard"] = None
    timing["write"] = time.perf_counter() - t0
    summary["timing"] = timing
    summary["wall_s"] = time.perf_counter() - t_start
    return summary


def write_shard(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Write ``path`` atomically (:func:`untwine.files.atomic_write`)."""
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
