"""The dataset on disk: shards, manifest, resume, verification and pictures.

Layout of a dataset folder::

    manifest.json              config, code version, one entry per finished episode, totals
    <shape>-<episode>.npz      one shard per episode (arrays: untwine.learn.samples)
    .<name>.tmp-<pid>...       a shard being written or staged (never read; removed on resume)
    <name>.damaged-<time>      a damaged shard that resume moved aside (and redid)

The shards are the truth. A worker writes its episode's shard under a hidden
staged name; the run's parent process renames it into place when it records
the episode and then rewrites the manifest, so a shard exists under its final
name only once it is complete, and a worker of a dead run (orphaned, killed)
never adds one. ``resume`` verifies every shard, moves damaged ones aside,
rebuilds the manifest's episodes from the shards (the whole manifest when it
was lost, from the first run's settings), deletes temporary files and runs
the episodes that have no valid shard, so no episode is done twice or skipped.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import time
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from untwine.collect.episode import CollectSpec
from untwine.episode import MAX_IDLE, CellSettings, bin_seed
from untwine.errors import UntwineError
from untwine.files import jsonable, save_figure, write_json_atomic
from untwine.learn.samples import (
    FORMAT,
    LABELS,
    MANIFEST,
    SCENE_KEY,
    VERSION,
    ManifestUnreadable,
    check_arrays,
    read_manifest,
    shard_files,
)


def code_version() -> dict[str, str | None]:
    from untwine import __version__

    commit = None
    try:
        root = Path(__file__).resolve().parents[3]
        r = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        commit = r.stdout.strip() or None if r.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"untwine": __version__, "commit": commit}


@dataclass
class Collection:
    """A dataset being collected: its configuration, episodes, and the finished ones."""

    out: Path
    config: dict[str, Any]
    specs: list[CollectSpec]
    episodes: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def missing(self) -> list[CollectSpec]:
        return [s for s in self.specs if s.key not in self.episodes]

    def totals(self) -> dict[str, Any]:
        counts = dict.fromkeys(LABELS, 0)
        per_shape: dict[str, dict[str, int]] = {}
        for s in self.specs:
            e = self.episodes.get(s.key)
            if e is None:
                continue
            row = per_shape.setdefault(s.shape, dict.fromkeys(LABELS, 0))
            for k in LABELS:
                counts[k] += int(e["counts"][k])
                row[k] += int(e["counts"][k])
        return {"counts": counts, "per_shape": per_shape, "samples": sum(counts.values())}

    def manifest(self) -> dict[str, Any]:
        done = [s for s in self.specs if s.key in self.episodes]
        eps = []
        for s in done:
            e = self.episodes[s.key]
            eps.append(
                {
                    k: e.get(k)
                    for k in (
                        "key",
                        "shard",
                        "counts",
                        "attempts",
                        "parts_at_start",
                        "valid",
                        "error",
                        "wall_s",
                        "cpu_s",
                        "timing",
                    )
                }
                | {"seed": s.seed}
            )
        t = self.totals()
        return {
            "format": FORMAT,
            "version": VERSION,
            "config": self.config,
            "episodes": eps,
            "counts": t["counts"],
            "per_shape": t["per_shape"],
            "samples": t["samples"],
            "complete": not self.missing,
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }

    def write_manifest(self) -> None:
        write_json_atomic(self.out / MANIFEST, self.manifest())

    def accept(self, result: dict[str, Any]) -> bool:
        """Move a finished episode's staged shard under its final name (only this process,
        the run's parent, does: a worker of a dead run never adds a shard). False when
        the episode has no shard."""
        staged = result.pop("staged", None)
        if staged is None or result.get("shard") is None:
            self.episodes.pop(result["key"], None)
            return False
        try:
            os.replace(self.out / staged, self.out / result["shard"])
        except OSError as exc:
            self.episodes.pop(result["key"], None)
            result["error"] = f"cannot store the shard: {exc}"
            return False
        return True


SPEC_DEFAULTS = CellSettings().to_dict()
"""Episode fields newer than some datasets (the cell settings), with the values shards
written before them had."""


def plan_collection(
    out: Path,
    shapes: list[str],
    n_parts: int,
    episodes: int,
    seed: int = 0,
    size: int = 256,
    lift: str = "gripper",
    max_attempts: int | None = None,
    sigma: float = 0.006,
    supervisor: str = "oracle",
    settings: CellSettings | None = None,
) -> Collection:
    """The episodes of a new dataset (``episodes`` per shape), seeded like the benchmark."""
    from untwine.sim.world import CellConfig

    if not 1 <= n_parts <= 200:
        raise UntwineError(f"--parts must be in 1..200, got {n_parts}")
    if episodes < 1:
        raise UntwineError(f"--episodes must be at least 1, got {episodes}")
    if not 32 <= size <= 1024:
        raise UntwineError(f"--size must be in 32..1024 pixels, got {size}")
    if lift not in ("gripper", "weld"):
        raise UntwineError(f"--lift must be gripper or weld, got {lift!r}")
    settings = settings or CellSettings()
    attempts = 3 * n_parts if max_attempts is None else max_attempts
    if attempts < 1:
        raise UntwineError(f"--max-attempts must be at least 1, got {attempts}")
    if not 0 < sigma < 0.1:
        raise UntwineError(f"the PullMap sigma must be in (0, 0.1) m, got {sigma}")
    specs = [
        CollectSpec(
            shape,
            ep,
            bin_seed(seed, shape, ep),
            n_parts,
            attempts,
            str(out),
            size,
            lift,
            sigma,
            supervisor,
            settings.collision,
            settings.physics,
        )
        for ep in range(episodes)  # episode-major: a collection stopped early covers every shape
        for shape in shapes
    ]
    config = {
        "shapes": shapes,
        "parts": n_parts,
        "episodes_per_shape": episodes,
        "seed": seed,
        "size": size,
        "lift": lift,
        "max_attempts": attempts,
        "sigma": sigma,
        "supervisor_policy": supervisor,
        "max_idle": MAX_IDLE,
        "supervisor": _supervisor_config(),
        "cell_settings": settings.to_dict(),
        "cell": jsonable(
            dataclasses.asdict(CellConfig().with_settings(settings.collision, settings.physics))
        ),
        "code": code_version(),
        "specs": [dataclasses.replace(s, out="").to_dict() for s in specs],
    }
    return Collection(Path(out), config, specs)


def _supervisor_config() -> dict[str, Any]:
    from untwine.oracle.supervisor import SupervisorConfig

    return dataclasses.asdict(SupervisorConfig())


def read_meta(path: Path) -> dict[str, Any]:
    """The JSON metadata of a shard; a one-line error naming the shard when it is damaged."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"][()]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise UntwineError(
            f"{path}: damaged shard ({exc}); `untwine data check {path.parent}` lists them"
        ) from None


def open_collection(
    out: Path, replan: Callable[[], Collection] | None = None
) -> tuple[Collection, list[str]]:
    """A dataset to resume, and notes on what was repaired.

    The shards are the truth: every one is verified (:func:`check_shard`); a
    damaged one is renamed ``<name>.damaged-<time>`` and its episode redone.
    When the manifest is lost or damaged, ``replan`` (the plan of the first
    run's settings) takes its place and the valid shards are taken into it,
    provided each holds the episode that the plan puts under its name.
    """
    out = Path(out)
    notes: list[str] = []
    rebuilt = False
    try:
        doc = read_manifest(out)
        config = doc["config"]
        specs = [CollectSpec(**dict(s, out=str(out))) for s in config["specs"]]
        listed = {e["key"]: e for e in doc.get("episodes", [])}
        col = Collection(out, config, specs)
    except ManifestUnreadable as exc:
        if replan is None or not shard_files(out):
            raise
        col, listed = replan(), {}
        notes.append(f"{exc}: rebuilt from the shards")
        rebuilt = True
    except (KeyError, TypeError, AttributeError) as exc:
        raise UntwineError(f"{out / MANIFEST}: not an untwine dataset manifest ({exc})") from None
    by_shard = {s.shard: s for s in col.specs}
    damaged: list[tuple[Path, str]] = []
    for p in shard_files(out):
        spec = by_shard.get(p.name)
        if spec is None and rebuilt:
            raise UntwineError(
                f"{p}: not an episode of the plan of these settings; to rebuild the manifest, "
                "give the first run's settings"
            )
        if spec is None:
            continue  # not of this plan: `untwine data check` reports it, nothing touches it
        try:
            meta, counts = check_shard(p, col.config.get("size"))
        except UntwineError as exc:
            damaged.append((p, str(exc)))
            continue
        planned = {k: v for k, v in spec.to_dict().items() if k != "out"}
        # fields added since the shard was written take their defaults (old shards resume)
        held = {k: v for k, v in (meta.get("spec") or planned).items() if k != "out"}
        held = {**{k: v for k, v in SPEC_DEFAULTS.items() if k not in held}, **held}
        if held != planned:
            wrong = sorted(k for k in planned if held.get(k) != planned[k])
            raise UntwineError(
                f"{p}: an episode of other settings ({', '.join(wrong)}) than this plan's; "
                "give the first run's settings, or move the shard away"
            )
        e = listed.get(spec.key)
        if e is None or e.get("shard") != p.name or e.get("counts") != counts:
            e = meta
        col.episodes[spec.key] = e
    if rebuilt and not col.episodes:
        raise UntwineError(
            f"{out}: no valid shard to rebuild the manifest from (nothing shows the settings)"
        )
    for p, why in damaged:  # only once the whole folder fits the plan
        aside = p.with_name(f"{p.name}.damaged-{time.strftime('%Y%m%d%H%M%S')}")
        p.rename(aside)
        notes.append(f"{why}: moved to {aside.name}, the episode is redone")
    return col, notes


def remove_temporaries(out: Path) -> int:
    n = 0
    for p in Path(out).glob(".*.tmp-*"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n


# ------------------------------------------------------------------ checking
@dataclass
class CheckReport:
    shards: int = 0
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(LABELS, 0))
    per_shape: dict[str, dict[str, int]] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    planned: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


def check_shard(path: Path, size: int | None = None) -> tuple[dict[str, Any], dict[str, int]]:
    """Verify one shard's arrays against the sample format and its metadata; returns
    (meta, counts)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "meta"}
            if "meta" not in z.files:
                raise ValueError("missing arrays ['meta']")
            meta = json.loads(str(z["meta"][()]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise UntwineError(f"{path.name}: unreadable ({exc})") from None
    check_arrays(path.name, arrays, size)
    maps = arrays["pick_maps"]
    n, m = len(maps), len(arrays["pull_depth"])
    labels = arrays["pick_label"]
    for i in range(n):
        on = maps[i].reshape(2, -1).any(axis=1)
        if labels[i] not in (0, 1) or on[1 - labels[i]] or not on[labels[i]]:
            raise UntwineError(f"{path.name}: pick sample {i} has inconsistent maps/label")
    counts = {"pick": int((labels == 0).sum()), "sep": int((labels == 1).sum()), "pull": m}
    if meta.get("counts") != counts:
        raise UntwineError(
            f"{path.name}: holds {counts} but its metadata says {meta.get('counts')}"
        )
    if meta.get("shard") != path.name:
        raise UntwineError(f"{path.name}: metadata names another shard ({meta.get('shard')})")
    return meta, counts


def check_dataset(out: Path) -> CheckReport:
    """Verify every shard and the manifest; report the counts."""
    out = Path(out)
    rep = CheckReport()
    doc = read_manifest(out)
    try:
        config = doc.get("config", {})
        size = config.get("size")
        specs = {CollectSpec(**dict(s, out=str(out))).shard: s for s in config.get("specs", [])}
        listed = {e["shard"]: e for e in doc.get("episodes", []) if e.get("shard")}
        if size is not None and not isinstance(size, int):
            raise TypeError(f"size {size!r}")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise UntwineError(f"{out / MANIFEST}: not an untwine dataset manifest ({exc})") from None
    rep.planned = len(specs)
    seen_keys: set[str] = set()
    for p in shard_files(out):
        try:
            meta, counts = check_shard(p, size)
        except UntwineError as exc:
            rep.problems.append(str(exc))
            continue
        if p.name not in specs:
            rep.problems.append(f"{p.name}: not an episode of this dataset's plan")
            continue
        key = meta.get("key")
        if key in seen_keys:
            rep.problems.append(f"{p.name}: episode {key} appears twice")
        seen_keys.add(key)
        rep.shards += 1
        shape = specs[p.name]["shape"]
        row = rep.per_shape.setdefault(shape, dict.fromkeys(LABELS, 0))
        for k in LABELS:
            rep.counts[k] += counts[k]
            row[k] += counts[k]
        e = listed.get(p.name)
        if e is None:
            rep.notes.append(f"{p.name}: not in the manifest yet (run collect --resume)")
        elif e.get("counts") != counts:
            rep.problems.append(f"{p.name}: manifest says {e.get('counts')}, shard holds {counts}")
        if not meta.get("valid", True):
            first = str(meta.get("error") or "").splitlines()[:1]
            rep.notes.append(f"{p.name}: episode ended early: {first[0] if first else '?'}")
    present = {p.name for p in shard_files(out)}
    for name in listed:
        if name not in present:
            rep.problems.append(f"{name}: listed in the manifest but missing")
    temps = list(out.glob(".*.tmp-*"))
    if temps:
        rep.notes.append(f"{len(temps)} temporary file(s) of interrupted writes (ignored)")
    if rep.shards < rep.planned:
        rep.notes.append(f"{rep.planned - rep.shards} planned episode(s) not collected yet")
    if doc.get("counts") is None:
        rep.problems.append("manifest has no counts")
    elif set(listed) == present:
        totals = doc.get("counts")
        if totals is not None and totals != rep.counts:
            rep.problems.append(f"manifest totals {totals} differ from the shards' {rep.counts}")
    return rep


# ------------------------------------------------------------------ samples
def sample_index(out: Path) -> list[tuple[Path, str, int]]:
    """Every sample as (shard, 'pick' or 'pull', index in the shard), in a fixed order."""
    items: list[tuple[Path, str, int]] = []
    for p in shard_files(out):
        meta = read_meta(p)
        c = meta.get("counts") if isinstance(meta, dict) else None
        if not isinstance(c, dict) or not all(isinstance(c.get(k), int) for k in LABELS):
            raise UntwineError(
                f"{p}: damaged shard metadata; `untwine data check {out}` lists them"
            )
        items += [(p, "pick", i) for i in range(c["pick"] + c["sep"])]
        items += [(p, "pull", i) for i in range(c["pull"])]
    return items


def load_sample(path: Path, kind: str, i: int) -> dict[str, Any]:
    try:
        return _load_sample(path, kind, i)
    except (OSError, ValueError, KeyError, IndexError, EOFError, zipfile.BadZipFile, zlib.error):
        raise UntwineError(
            f"{path}: damaged shard; `untwine data check {path.parent}` lists them"
        ) from None


def _load_sample(path: Path, kind: str, i: int) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        if kind == "pick":
            scene = z[SCENE_KEY][i] if SCENE_KEY in z.files else None
            return {
                "scene": scene,
                "kind": "pick",
                "label": LABELS[int(z["pick_label"][i])],
                "depth": z["pick_depth"][i],
                "pickmap": z["pick_maps"][i, 0],
                "sepmap": z["pick_maps"][i, 1],
                "pixel_size": float(z["pick_pixel_size"][i]),
                "attempt": int(z["pick_attempt"][i]),
                "part": int(z["pick_part"][i]),
                "shard": path.name,
            }
        return {
            "kind": "pull",
            "label": "pull",
            "depth": z["pull_depth"][i],
            "pullmap": z["pull_map"][i].astype(np.float32),
            "point": tuple(float(x) for x in z["pull_point"][i]),
            "angle": float(z["pull_angle"][i]),
            "pixel_size": float(z["pull_pixel_size"][i]),
            "attempt": int(z["pull_attempt"][i]),
            "part": int(z["pull_part"][i]),
            "shard": path.name,
        }


def draw_sample(sample: dict[str, Any], path: Path) -> Path:
    """A PNG of one sample: the height map and its label map(s) overlaid (fig. 3.7)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depth = sample["depth"]
    ps = sample["pixel_size"]
    extent = (0, depth.shape[1] * ps * 100, depth.shape[0] * ps * 100, 0)  # cm
    if sample["kind"] == "pick":
        panels = [
            ("height map", None),
            ("PickMap", sample["pickmap"]),
            ("SepMap", sample["sepmap"]),
        ]
        if sample.get("scene") is not None:
            panels += [("scene PickMap", sample["scene"][0]), ("scene SepMap", sample["scene"][1])]
    else:
        panels = [("height map (pull points right)", None), ("PullMap", sample["pullmap"])]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.4))
    low = depth[depth < depth.max() - 1e-4]  # the walls reach the rim: scale to the pile
    vmax = float(low.max()) * 1000 if low.size and low.max() > 0 else None
    for ax, (title, m) in zip(np.atleast_1d(axes), panels, strict=True):
        ax.imshow(depth * 1000, cmap="gray", extent=extent, vmin=0, vmax=vmax)
        if m is not None:
            ax.imshow(
                np.ma.masked_where(m <= 0.01, m),
                cmap="autumn",
                alpha=0.6,
                extent=extent,
                vmin=0,
                vmax=1,
            )
        if sample["kind"] == "pull":
            u, v = sample["point"]
            x, y = (u + 0.5) * ps * 100, (v + 0.5) * ps * 100
            ax.annotate(
                "",
                xy=(x + 3, y),
                xytext=(x, y),
                arrowprops={"arrowstyle": "->", "color": "cyan", "lw": 2},
            )
        ax.set_title(title)
        ax.set_xlabel("cm")
    fig.suptitle(
        f"{sample['shard']} attempt {sample['attempt']}: {sample['label']} (part {sample['part']})"
    )
    fig.tight_layout()
    return save_figure(fig, path, dpi=80)
