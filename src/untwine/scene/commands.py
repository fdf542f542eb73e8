"""``untwine sim`` and ``untwine view``: build a bin, take pictures, run one FGE attempt."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from untwine.episode import CellSettings, EpisodeHooks, Step, add_cell_arguments, run_attempts
from untwine.errors import UntwineError
from untwine.files import atomic_write, check_destination, write_json_atomic


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("sim", help="build and settle a simulated bin, take pictures, pick")
    _scene_args(p)
    p.add_argument("--noise", action="store_true", help="structured-light noise on the depth")
    p.add_argument("--pick", action="store_true", help="one attempt of the fge policy")
    p.add_argument(
        "--action",
        metavar="KIND",
        help="harness piles: one of table 4.1's actions (a_dl ... a_tfs) at the top harness grasp",
    )
    p.add_argument("--weld", action="store_true", help="lift by weld instead of the gripper")
    p.add_argument("--depth", metavar="OUT.png", help="save the depth image (16-bit mm PNG)")
    p.add_argument("--rgb", metavar="OUT.png", help="save a colour picture of the bin")
    p.add_argument(
        "--video", metavar="OUT.mp4", help="record the pick or action (needs --pick or --action)"
    )
    p.add_argument(
        "--json",
        metavar="OUT.json",
        help="write parts, outcome and timings (harness piles: pairwise crossing figures too)",
    )
    p.add_argument("--save-pile", metavar="P.npz", help="save the settled bin (simulator state)")
    p.add_argument(
        "--load-pile",
        metavar="P.npz",
        help="start from a saved bin instead of dropping one (its parts unless --parts)",
    )
    p.set_defaults(func=run_sim)
    v = subparsers.add_parser("view", help="open MuJoCo's viewer on a simulated bin")
    _scene_args(v)
    v.set_defaults(func=run_view)


def _scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--parts",
        action="append",
        metavar="SHAPE:N",
        help="shape name or part .json with a count, e.g. u_bolt:20 (repeatable)",
    )
    p.add_argument("--seed", type=int, default=0)
    add_cell_arguments(p)


def _make_cell(args: argparse.Namespace) -> tuple[Any, list[str]]:
    """The cell of ``args`` (dropped, or a loaded pile) and its part specs."""
    import dataclasses

    from untwine.sim.cell import SimCell
    from untwine.sim.harness import HarnessSpec
    from untwine.sim.parts import expand_parts
    from untwine.sim.piles import read_pile
    from untwine.sim.world import CellConfig

    pile = read_pile(args.load_pile) if getattr(args, "load_pile", None) else None
    parts = args.parts or (pile.parts if pile is not None else ["u_bolt:20"])
    shapes = expand_parts(parts)
    harness = any(isinstance(s, HarnessSpec) for s in shapes)
    settings = CellSettings.from_args(args)
    if harness and not settings.is_default:
        raise UntwineError(
            "--collision cuboid and --physics thesis are for rigid parts; "
            "a wire harness has its own model"
        )
    base = CellConfig.for_harnesses() if harness else CellConfig()
    if not settings.is_default:
        base = base.with_settings(settings.collision, settings.physics)
    noise = bool(getattr(args, "noise", False))
    cell = SimCell(dataclasses.replace(base, camera=dataclasses.replace(base.camera, noise=noise)))
    if pile is None:
        cell.reset(shapes, seed=args.seed)
    else:
        cell.reset_empty(shapes)
        pile.check_model(cell.model)
        cell.set_state(pile.state)
        cell.timing = {"settle_s": 0.0, "settle_sim_s": 0.0}
    return cell, [str(x) for x in parts]


def run_sim(args: argparse.Namespace) -> int:
    from untwine.cell import HARNESS_ACTIONS

    if args.action is not None and args.action not in HARNESS_ACTIONS:
        raise UntwineError(f"unknown action {args.action!r}; known: {', '.join(HARNESS_ACTIONS)}")
    if args.action is not None and args.pick:
        raise UntwineError("--pick and --action are two attempts: give one")
    acting = args.pick or args.action is not None
    if args.video and not acting:
        raise UntwineError("--video records the pick or the action: add --pick or --action")
    if args.seed < 0:
        raise UntwineError(f"--seed must be a non-negative integer, got {args.seed}")
    for out in (args.json, args.depth, args.rgb, args.video):
        if out:
            check_destination(out)
    t0 = time.perf_counter()
    cell, parts = _make_cell(args)
    timing = {"reset_s": time.perf_counter() - t0, **cell.timing}
    if args.save_pile:
        from untwine.sim.piles import write_pile

        write_pile(args.save_pile, cell.get_state(), parts, args.seed, cell.model)
    tangle = None
    if cell.idx.harnesses:
        from untwine.oracle.tangle import pile_summary

        tangle = pile_summary(cell.cable_skeletons())
        print(
            f"pile: {tangle['crossing_pairs']} pairs of harnesses cross, "
            f"{tangle['interlocked_pairs']} interlocked ({tangle['crossings']} crossings)"
        )
    t1 = time.perf_counter()
    frame = cell.observe("main")
    timing["observe_s"] = time.perf_counter() - t1
    if args.depth:
        _save_depth(frame.data, args.depth)
    if args.rgb:
        _save_png(_rgb(cell), args.rgb)
    if args.action is not None and not cell.idx.harnesses:
        cell.close()
        raise UntwineError(
            f"--action {args.action} is a wire-harness action: try --parts harness_74:12"
        )
    outcome = None
    if acting:
        frames: list[np.ndarray] = []
        if args.video:
            import mujoco

            renderer = mujoco.Renderer(cell.model, 360, 480)
            shown = mujoco.MjvOption()
            shown.geomgroup[:] = 1  # the gripper too (its group is hidden from the depth camera)
            shown.sitegroup[:] = 0
            view = _video_camera()

            def grab(c) -> None:  # noqa: ANN001
                renderer.update_scene(c.data, camera=view, scene_option=shown)
                frames.append(renderer.render().copy())

            cell.frame_callback = grab
        t2 = time.perf_counter()
        if args.action is not None:
            outcome = _harness_action(cell, args.action, timing)
        else:
            step = _one_attempt(cell, "weld" if args.weld else "gripper", timing)
            if not step.actions:
                raise UntwineError("FGE found no graspable point in the main bin")
            if not step.outcomes:
                raise UntwineError(f"the pick failed: {step.record.info['error']}")
            outcome = step.outcomes[0]
        timing["pick_s"] = time.perf_counter() - t2
        cell.frame_callback = None
        action = outcome.action
        if args.video:
            _save_video(frames, args.video)
        what = "pick" if args.action is None else action.kind
        print(
            f"{what} at ({action.x:.3f}, {action.y:.3f}, {action.z:.3f}) yaw {action.yaw:.2f}: "
            f"transported {outcome.transported} failure {outcome.failure} "
            f"({outcome.duration_s:.1f} s modelled, {timing['pick_s']:.2f} s wall)"
        )
        if args.action is not None:
            where: dict[str, list[int]] = {}
            for i, loc in sorted(outcome.destinations.items()):
                where.setdefault(loc, []).append(int(i))
            print(
                "harnesses: "
                + ", ".join(
                    f"{loc} {where[loc]}" for loc in ("goal", "main", "outside") if loc in where
                )
                + (
                    "; success (exactly one in the goal bin)"
                    if len(where.get("goal", [])) == 1
                    else ""
                )
            )
    print(
        f"{cell.n_parts} parts settled in {timing['settle_s']:.2f} s "
        f"({timing['settle_sim_s']:.2f} s simulated)"
    )
    if args.json:
        doc = {
            "parts": cell.part_poses(),
            "outcome": outcome.to_dict() if outcome is not None else None,
            "timing_s": timing,
            "seed": args.seed,
            "cell": cell.cfg.settings,
        }
        if tangle is not None:
            doc["tangle"] = tangle
        write_json_atomic(args.json, doc)
    cell.close()
    return 0


def _one_attempt(cell: Any, lift: str, timing: dict[str, float]) -> Step:
    """One attempt of the ``fge`` policy on the main bin, through the episode loop."""
    from untwine.policies import make_policy

    class Keep(EpisodeHooks):
        step: Step | None = None

        def after_attempt(self, cell: Any, step: Step) -> None:
            self.step = step

    hooks = Keep()
    loop_timing: dict[str, float] = {}
    run_attempts(cell, make_policy("fge"), hooks, "sim", 1, lift, loop_timing)
    timing["observe_s"] = loop_timing["observe"]
    timing["detect_s"] = loop_timing["decide"]
    assert hooks.step is not None
    return hooks.step


def _harness_action(cell: Any, kind: str, timing: dict[str, float]) -> Any:
    """One of table 4.1's actions at the top harness grasp of the main bin (the ``dl``
    policy's, as the actions bench takes it by default: the grasp's position, yaw and
    width with the action's motion)."""
    import dataclasses

    from untwine.errors import PhysicsError
    from untwine.policies import make_policy

    t0 = time.perf_counter()
    grasp = make_policy("dl").act(cell.observation("main"))
    timing["detect_s"] = time.perf_counter() - t0
    if grasp is None:
        raise UntwineError("FGE found no graspable point in the main bin")
    try:
        outcome = cell.execute(dataclasses.replace(grasp, kind=kind))
    except PhysicsError as exc:
        raise UntwineError(f"the {kind} action failed: physics: {exc}") from None
    if not outcome.valid:
        raise UntwineError(f"the {kind} action failed: the simulation became invalid")
    return outcome


def _video_camera():  # noqa: ANN202
    import mujoco

    cam = mujoco.MjvCamera()
    # from the side of the row of bins and high enough to see into them
    cam.lookat[:] = (0.0, -0.12, 0.06)
    cam.distance = 0.85
    cam.azimuth = 0.0
    cam.elevation = -62.0
    return cam


def _rgb(cell) -> np.ndarray:  # noqa: ANN001
    import mujoco

    r = mujoco.Renderer(cell.model, cell.cfg.camera.height, cell.cfg.camera.width)
    mujoco.mj_forward(cell.model, cell.data)
    r.update_scene(cell.data, camera=cell.idx.cameras["main"], scene_option=cell._cam().option)
    img = r.render().copy()
    r.close()
    return img


def _save_png(img: np.ndarray, path: str | Path) -> None:
    from PIL import Image

    with atomic_write(path) as tmp:
        Image.fromarray(img).save(tmp, format="PNG")


def _save_depth(depth: np.ndarray, path: str) -> None:
    import cv2

    mm = np.where(np.isfinite(depth), np.round(depth * 1000.0), 0).astype(np.uint16)
    ok, png = cv2.imencode(".png", mm)
    if not ok:
        raise UntwineError(f"could not encode the depth image for {path}")
    with atomic_write(path) as tmp:
        tmp.write_bytes(png.tobytes())


def _save_video(frames: list[np.ndarray], path: str) -> None:
    """Write an mp4 with imageio-ffmpeg; a PNG sequence only when those packages are missing."""
    if not frames:
        raise UntwineError("no video frames were recorded")
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401 - imageio needs it for mp4
    except ImportError:
        out = Path(path).with_suffix("")
        out.mkdir(parents=True, exist_ok=True)
        for i, f in enumerate(frames):
            _save_png(f, str(out / f"frame_{i:04d}.png"))
        print(
            f"no mp4 writer (pip install imageio imageio-ffmpeg): "
            f"wrote {len(frames)} frames to {out}/"
        )
        return
    # macro_block_size 1: keep the frame size as rendered (the codec pads odd sizes itself)
    with (
        atomic_write(path) as tmp,
        imageio.get_writer(tmp, fps=30, codec="libx264", macro_block_size=1) as w,
    ):
        for f in frames:
            w.append_data(np.ascontiguousarray(f))


def run_view(args: argparse.Namespace) -> int:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UntwineError("no display found: `untwine view` needs a screen (try `untwine sim`)")
    cell, _ = _make_cell(args)
    try:
        import mujoco.viewer
    except ImportError as exc:
        raise UntwineError(f"MuJoCo's viewer is unavailable: {exc}") from None
    with mujoco.viewer.launch_passive(cell.model, cell.data) as viewer:
        while viewer.is_running():
            cell.step(5)
            viewer.sync()
            time.sleep(0.01)
    return 0
