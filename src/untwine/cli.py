"""The ``untwine`` command.

Each subcommand lives beside the code it drives, in a module that exposes
``register(subparsers)``; that function adds its parser and sets
``func(args) -> int``. Modules are imported only when their command runs, so
``untwine detect`` never imports MuJoCo.

Errors of the project's own type print one line on stderr and exit with 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from typing import Any

from untwine.errors import UntwineError

# command name -> module that registers it
COMMANDS: dict[str, str] = {
    "detect": "untwine.vision.commands",
    "sim": "untwine.scene.commands",
    "view": "untwine.scene.commands",
    "bench": "untwine.bench.commands",
    "train": "untwine.learn.commands",
    "demo": "untwine.bench.commands",
    "collect": "untwine.collect.commands",
    "data": "untwine.collect.commands",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="untwine", description="Robotic bin picking of entangled objects."
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = [COMMANDS[only]] if only is not None else list(dict.fromkeys(COMMANDS.values()))
    for module in modules:
        importlib.import_module(module).register(sub)
    for name in COMMANDS:
        if name not in sub.choices:
            # keep the listing complete without importing heavy modules
            sub.add_parser(name, help=f"see `untwine {name} --help`")
    return parser


def _version() -> str:
    from untwine import __version__

    return f"untwine {__version__}"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    command = next((a for a in argv if not a.startswith("-")), None)
    only = command if command in COMMANDS else None
    previous = _terminate_like_ctrl_c()
    try:
        parser = build_parser(only)
        args = parser.parse_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 0 if not argv else 2
        return int(args.func(args) or 0)
    except UntwineError as exc:
        print(f"untwine: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("untwine: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _terminate_like_ctrl_c() -> Any:
    """SIGTERM is handled as Ctrl-C: finished work is kept and the resume command printed.
    Returns the previous handler (None where none can be set: not the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _terminate)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
