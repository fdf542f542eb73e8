"""``untwine bench`` and ``untwine demo``."""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from rich.console import Console
from rich.table import Table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: perception speed, simulator speed, tasks")
    p.add_argument("target", nargs="?", choices=("perception",), default="perception",
                   help="what to benchmark")
    p.add_argument("--images", type=Path, default=None,
                   help="folder of depth images (default: ../shared/real-depth)")
    p.add_argument("--pixel-size", type=float, default=0.0005)
    p.add_argument("--height-range", type=float, default=0.13)
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=run_bench)

    d = sub.add_parser("demo", help="the main job: a short run that shows untwine working")
    d.add_argument("--out", type=Path, default=Path("out/demo"))
    d.set_defaults(func=run_demo)


def run_bench(args: argparse.Namespace) -> int:
    from untwine.bench.perception import bench_perception

    rows = bench_perception(args.images, args.pixel_size, args.height_range, args.repeats)
    table = Table(title="perception, one core (median ms per image)")
    for col in ("image", "size", "FGE (ms)", "emap (ms)", "grasps"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r.image, f"{r.width}x{r.height}", f"{r.fge_ms:.1f}", f"{r.emap_ms:.1f}",
                      str(r.n_grasps))
    if rows:
        table.add_row("median", "", f"{statistics.median(r.fge_ms for r in rows):.1f}",
                      f"{statistics.median(r.emap_ms for r in rows):.1f}", "")
    Console().print(table)
    return 0


def run_demo(args: argparse.Namespace) -> int:
    from untwine.vision.draw import overlay, save_png
    from untwine.vision.emap import detect_emap_grasps
    from untwine.vision.fge import detect_grasps
    from untwine.vision.synthetic import random_scene

    console = Console()
    frame, _ = random_scene(seed=7, n_parts=14, size=(480, 480))
    fge = detect_grasps(frame)
    emap, result = detect_emap_grasps(frame)
    out = args.out
    a = save_png(overlay(frame, fge[:5], title="FGE: top 5 grasps"), out / "fge.png")
    b = save_png(overlay(frame, emap[:5], side_map=result.emap,
                         title="EMap: top 5 grasps and the entanglement map"), out / "emap.png")
    console.print(f"synthetic pile of 14 parts: FGE found {len(fge)} grasps, EMap {len(emap)}")
    console.print(f"overlay pictures: {a} and {b}")
    return 0
