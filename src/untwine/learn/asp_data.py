"""ASPNet's data, defined once: one shard per harness scene, every tried (grasp, action).

A harness dataset is a folder of compressed npz shards, one per scene (a saved
pile): the height map the policy saw, the FGE grasp candidates, and for each
grasp the outcome of each of the seven actions tried from the same restored
state. The thesis's real-robot data hold one action per scene; ours may hold
all of them (``protocol`` "all") or one (``protocol`` "one", the thesis's), in
the same format: untried pairs are marked -1.

Arrays of a shard (:data:`SHARD_FIELDS`), and a JSON string ``meta`` (the
scene's shape, index, seed, harness count, protocol and one record per trial:
where the harnesses went, modelled time, peak wrist force).

Imports numpy and OpenCV only (no torch), so that reading a dataset is cheap.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from untwine.errors import UntwineError
from untwine.files import atomic_write
from untwine.learn.asp import ACTIONS, AspSample
from untwine.learn.samples import Framing

FORMAT = "untwine-harness-trials"
VERSION = 1
UNTRIED = -1
PROTOCOLS = ("all", "one")
"""``all``: every action from each grasp's restored state; ``one``: one action per scene,
as the thesis collected its data."""
SUCCESS = {
    "placed": "exactly one harness in the goal bin",
    "alone": "exactly one harness in the goal bin and none dragged out of the bins",
}
"""What a training label calls a success: ``placed`` is the shard's ``outcome`` (the
thesis's count); ``alone`` also needs that no other harness the trial moved ended outside
the bins (read from the trial records in ``meta``)."""

SHARD_FIELDS: dict[str, tuple[type, int]] = {
    "height": (np.float32, 2),  # (H, W) metres above the bin floor, missing 0
    "pixel_size": (np.float32, 0),  # metres per pixel of the height map
    "grasps": (np.float32, 2),  # (G, 2) grasp centre (u, v) in height-map pixels
    "grasp_pose": (np.float32, 2),  # (G, 4) x, y, z, yaw in the world (metres, radians)
    "fge": (np.float32, 1),  # (G,) FGE score of each grasp
    "outcome": (np.int8, 2),  # (G, 7) 1 success, 0 failure, -1 untried or invalid
}


def write_shard(
    path: Path,
    height: np.ndarray,
    pixel_size: float,
    grasps: np.ndarray,
    grasp_pose: np.ndarray,
    fge: np.ndarray,
    outcome: np.ndarray,
    meta: dict[str, Any],
) -> None:
    """One scene's shard, atomically (a kill leaves the old file or none)."""
    arrays = {
        "height": np.nan_to_num(np.asarray(height, np.float32), nan=0.0),
        "pixel_size": np.float32(pixel_size),
        "grasps": np.asarray(grasps, np.float32).reshape(-1, 2),
        "grasp_pose": np.asarray(grasp_pose, np.float32).reshape(-1, 4),
        "fge": np.asarray(fge, np.float32).reshape(-1),
        "outcome": np.asarray(outcome, np.int8).reshape(-1, len(ACTIONS)),
    }
    doc = {"format": FORMAT, "version": VERSION, **meta}
    check_shard(str(path), arrays, doc)
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(doc, allow_nan=False)), **arrays)


def check_shard(name: str, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """One line for the first thing that breaks the format."""
    if meta.get("format") != FORMAT:
        raise UntwineError(f"{name}: not a harness-trials shard")
    for key, (dtype, ndim) in SHARD_FIELDS.items():
        if key not in arrays:
            raise UntwineError(f"{name}: missing array {key!r}")
        a = arrays[key]
        if a.dtype != dtype or a.ndim != ndim:
            raise UntwineError(f"{name}: {key} must be {np.dtype(dtype)} with {ndim} axes")
    g = len(arrays["grasps"])
    if arrays["fge"].shape != (g,) or arrays["grasp_pose"].shape != (g, 4):
        raise UntwineError(f"{name}: {g} grasps but other grasp arrays disagree")
    if arrays["outcome"].shape != (g, len(ACTIONS)):
        raise UntwineError(f"{name}: outcome must be ({g}, {len(ACTIONS)})")
    if not np.isin(arrays["outcome"], (UNTRIED, 0, 1)).all():
        raise UntwineError(f"{name}: outcome values must be -1, 0 or 1")
    h = arrays["height"]
    if h.size == 0 or not np.all(np.isfinite(h)):
        raise UntwineError(f"{name}: the height map is empty or not finite")
    if not float(arrays["pixel_size"]) > 0:
        raise UntwineError(f"{name}: pixel_size must be positive")
    if g:
        u, v = arrays["grasps"][:, 0], arrays["grasps"][:, 1]
        if not (np.all((u >= 0) & (u <= h.shape[1] - 1) & (v >= 0) & (v <= h.shape[0] - 1))):
            raise UntwineError(f"{name}: a grasp lies outside the height map")
    if meta.get("protocol") not in PROTOCOLS:
        raise UntwineError(f"{name}: protocol must be one of {', '.join(PROTOCOLS)}")


def read_shard(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise UntwineError(f"{path}: not a readable shard ({exc})") from None
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except (KeyError, json.JSONDecodeError):
        raise UntwineError(f"{path}: no readable meta") from None
    if not isinstance(meta, dict):
        raise UntwineError(f"{path}: meta is not a JSON object")
    check_shard(str(path), arrays, meta)
    return arrays, meta


def shard_paths(folder: Path) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise UntwineError(f"{folder}: no such dataset folder (make one with `untwine collect`)")
    return sorted(p for p in folder.glob("*.npz") if not p.name.startswith("."))


@dataclass
class AspData:
    """A dataset in memory: one framed image per scene, one sample per tried pair."""

    images: np.ndarray
    """(scenes, size, size) float32 heights, framed like the policy's input."""
    samples: list[AspSample]
    uv: np.ndarray
    """(samples, 2) float32 grasp position in the framed image (:func:`frame_uv`, 0..1)."""
    scene_names: list[str]
    grasps: list[np.ndarray]
    """Per scene: (G, 2) grasp positions in the framed image (:func:`frame_uv`)."""
    fge: list[np.ndarray]
    """Per scene: (G,) FGE scores."""
    outcome: list[np.ndarray]
    """Per scene: (G, 7) outcomes (-1 untried)."""

    @property
    def size(self) -> int:
        return int(self.images.shape[-1])

    def truth(self) -> dict[tuple[int, int], dict[str, bool]]:
        """Every tried action's outcome by (scene, grasp)."""
        out: dict[tuple[int, int], dict[str, bool]] = {}
        for s, o in enumerate(self.outcome):
            for g in range(len(o)):
                out[(s, g)] = {a: bool(o[g, k]) for k, a in enumerate(ACTIONS) if o[g, k] >= 0}
        return out


def frame_uv(framing: Framing, uv: np.ndarray) -> np.ndarray:
    """Height-map pixel centres -> positions in the framed image as fractions of its side,
    measured from its outer edge (pixel ``k``'s centre is ``(k + 0.5) / size``), the frame
    of ``grid_sample`` with ``align_corners=False``."""
    pts = np.array([framing.point(float(u), float(v)) for u, v in np.asarray(uv).reshape(-1, 2)])
    return ((pts.reshape(-1, 2) + 0.5) / framing.size).astype(np.float32)


def trial_outcomes(
    name: str, outcome: np.ndarray, meta: dict[str, Any], success: str = "placed"
) -> np.ndarray:
    """A shard's (G, 7) labels under ``success`` (:data:`SUCCESS`): ``placed`` is the
    shard's ``outcome``; ``alone`` turns to failures the successes whose trial record
    (``meta["trials"]``: grasp, action, outside, moved) has a harness it moved outside the
    bins. One line for a shard whose records do not say where the harnesses went."""
    if success not in SUCCESS:
        raise UntwineError(f"unknown success label {success!r}; known: {', '.join(SUCCESS)}")
    out = np.array(outcome, np.int8, copy=True)
    if success == "placed":
        return out
    trials = meta.get("trials")
    if not isinstance(trials, list):
        raise UntwineError(f"{name}: no trial records in meta; --success alone needs them")
    for r in trials:
        if not (isinstance(r, dict) and r.get("valid") and r.get("success")):
            continue
        if "outside" not in r or "moved" not in r or "grasp" not in r:
            raise UntwineError(
                f"{name}: a trial record does not say where the harnesses went "
                "(outside, moved); --success alone needs it"
            )
        try:
            g, k = int(r["grasp"]), ACTIONS.index(str(r.get("action")))
        except ValueError:
            raise UntwineError(f"{name}: a trial record names no known action") from None
        if not 0 <= g < len(out):
            raise UntwineError(f"{name}: a trial record's grasp {g} is not in the shard")
        if set(r["outside"]) & set(r["moved"]) and out[g, k] == 1:
            out[g, k] = 0
    return out


def load_dataset(folders: list[Path] | Path, size: int, success: str = "placed") -> AspData:
    """Every shard of ``folders``, framed at ``size`` pixels, labelled as ``success`` says
    (:func:`trial_outcomes`)."""
    if isinstance(folders, (str, Path)):
        folders = [Path(folders)]
    paths = [p for f in folders for p in shard_paths(Path(f))]
    if not paths:
        raise UntwineError(
            f"no harness-trial shards in {', '.join(str(f) for f in folders)} "
            "(make them with `untwine collect --task harness`)"
        )
    images, samples, uvs, names, grasps, fges, outcomes = [], [], [], [], [], [], []
    for scene, p in enumerate(paths):
        arrays, meta = read_shard(p)
        framing = Framing.of(arrays["height"].shape, size)
        images.append(framing.heights(arrays["height"]))
        g_uv = frame_uv(framing, arrays["grasps"])
        names.append(str(meta.get("name", p.stem)))
        grasps.append(g_uv)
        fges.append(arrays["fge"].astype(np.float32))
        labels = trial_outcomes(str(p), arrays["outcome"], meta, success)
        outcomes.append(labels)
        for g, row in enumerate(labels):
            for k, o in enumerate(row):
                if o == UNTRIED:
                    continue
                samples.append(AspSample(scene, g, ACTIONS[k], bool(o)))
                uvs.append(g_uv[g])
    return AspData(
        np.stack(images).astype(np.float32),
        samples,
        np.array(uvs, np.float32).reshape(-1, 2),
        names,
        grasps,
        fges,
        outcomes,
    )


def split_scenes(n_scenes: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Training and validation scenes (whole scenes, so no image is in both)."""
    if n_scenes < 2:
        raise UntwineError(f"need at least 2 scenes to hold some out for validation: {n_scenes}")
    if not 0.0 < val_fraction < 1.0:
        raise UntwineError(f"the validation fraction must be in (0, 1), got {val_fraction}")
    order = np.random.default_rng([seed, 7]).permutation(n_scenes)
    n_val = min(max(1, round(val_fraction * n_scenes)), n_scenes - 1)
    return sorted(int(i) for i in order[n_val:]), sorted(int(i) for i in order[:n_val])
