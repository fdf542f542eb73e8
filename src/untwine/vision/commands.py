"""``untwine detect``: ranked grasps on one depth image or height map."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from untwine.errors import UntwineError
from untwine.files import check_destination, write_json_atomic
from untwine.vision.depth import CameraIntrinsics, DepthFrame
from untwine.vision.grasp import Grasp
from untwine.vision.io import image_size, load_depth


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "detect",
        help="rank grasps on a depth image (FGE or entanglement-avoiding)",
        description="Detect parallel-jaw grasps on one depth image or height map.",
    )
    p.add_argument(
        "image", help=".npz (depth+K or height), .npy, 16-bit PNG (mm) or 8-bit height-map PNG"
    )
    p.add_argument("--method", choices=("fge", "emap"), default="fge")
    p.add_argument(
        "--pixel-size",
        type=float,
        default=None,
        help="metres per pixel of a height map (e.g. 0.0005)",
    )
    p.add_argument(
        "--height-range",
        type=float,
        default=None,
        help="metres spanned by grey levels 0..255 of an 8-bit height map (e.g. 0.13)",
    )
    p.add_argument(
        "--intrinsics",
        default=None,
        metavar="FX,FY,CX,CY",
        help="pinhole intrinsics in pixels for a 16-bit or .npy depth image",
    )
    p.add_argument("--top", type=int, default=10, help="how many grasps to report")
    p.add_argument("--json", dest="json_out", default=None, metavar="OUT.json")
    p.add_argument("--overlay", default=None, metavar="OUT.png")
    p.set_defaults(func=run_detect)


def parse_intrinsics(text: str, width: int, height: int) -> CameraIntrinsics:
    try:
        fx, fy, cx, cy = (float(x) for x in text.split(","))
    except ValueError:
        raise UntwineError(f"--intrinsics wants FX,FY,CX,CY in pixels, got {text!r}") from None
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise UntwineError(f"--intrinsics wants finite FX,FY > 0 and CX,CY, got {text!r}")
    return CameraIntrinsics(fx, fy, cx, cy, width, height)


def detect(frame: DepthFrame, method: str, top: int) -> tuple[list[Grasp], dict, object]:
    """Run one detector: (grasps, timings in ms, the map to show beside the picture)."""
    from untwine.vision.fge import FGEConfig, detect_grasps  # scipy: after the input checks

    t0 = time.perf_counter()
    config = FGEConfig(top_k=max(top, 1))
    side = None
    if method == "fge":
        grasps = detect_grasps(frame, config=config)
    elif method == "emap":
        from untwine.vision.emap import detect_emap_grasps

        grasps, result = detect_emap_grasps(frame, fge_config=config)
        side = result.emap
    else:
        raise UntwineError(f"unknown method {method!r}: choose fge or emap")
    timing = {"total": (time.perf_counter() - t0) * 1e3}
    return grasps[:top], timing, side


def run_detect(args: argparse.Namespace) -> int:
    if args.top < 1:
        raise UntwineError("--top must be at least 1")
    for out in (args.json_out, args.overlay):
        if out:
            check_destination(out)
    intr = None
    if args.intrinsics:
        w, h = image_size(args.image)
        intr = parse_intrinsics(args.intrinsics, w, h)
    t0 = time.perf_counter()
    frame = load_depth(
        args.image, pixel_size=args.pixel_size, height_range=args.height_range, intrinsics=intr
    )
    load_ms = (time.perf_counter() - t0) * 1e3
    hm = frame.height_map()
    grasps, timing, side = detect(hm, args.method, args.top)
    timing["load"] = load_ms
    console = Console()
    table = Table(
        title=f"{args.method} grasps on {Path(args.image).name} "
        f"({hm.width}x{hm.height} px, {hm.pixel_size * 1e3:.3g} mm/px)"
    )
    for col in ("rank", "u", "v", "yaw (deg)", "width (mm)", "height (mm)", "score"):
        table.add_column(col, justify="right")
    for i, g in enumerate(grasps):
        table.add_row(
            str(i + 1),
            f"{g.u:.1f}",
            f"{g.v:.1f}",
            f"{g.yaw * 57.29578:.1f}",
            f"{g.width * 1e3:.1f}",
            f"{g.height * 1e3:.1f}",
            f"{g.score:.3f}",
        )
    console.print(table)
    if not grasps:
        console.print("no graspable position found")
    console.print(f"detection took {timing['total']:.1f} ms")
    if args.json_out:
        doc = {
            "method": args.method,
            "image": str(args.image),
            "grasps": [g.to_dict() for g in grasps],
            "timing_ms": timing,
        }
        write_json_atomic(args.json_out, doc, indent=2)
        console.print(f"grasps written to {args.json_out}")
    if args.overlay:
        from untwine.vision.draw import overlay, save_png

        pic = overlay(hm, grasps, side_map=side, title=f"{args.method}: {len(grasps)} grasps")
        save_png(pic, args.overlay)
        console.print(f"overlay written to {args.overlay}")
    return 0
