"""Writing files so that a crash, a kill or a wrong path never leaves damage behind.

Everything untwine writes for keeps (JSON logs, manifests, dataset shards,
checkpoints, pictures) goes through :func:`atomic_write`: the data go to a
hidden temporary file beside the target, are flushed to disk, and the file is
renamed over the target in one step, so readers see the old file or the new
one, never a mix. The writer replaces only regular files: a device, a
directory, a FIFO or a socket at the path is refused with one line, and a
symbolic link is written *through* (the file it points to is replaced, the
link stays). Commands check their destinations with :func:`check_destination`
and :func:`check_folder` before any work starts. Like :mod:`untwine.errors`
this module imports nothing else of untwine, so ``untwine.vision`` may use it
on a robot PC.
"""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from untwine.errors import UntwineError


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "directory"),
        (stat.S_ISCHR, "character device"),
        (stat.S_ISBLK, "block device"),
        (stat.S_ISFIFO, "FIFO"),
        (stat.S_ISSOCK, "socket"),
    ):
        if test(mode):
            return name
    return "special file"


def output_target(path: str | Path) -> Path:
    """The regular file that writing ``path`` replaces: a symbolic link is followed.

    Raises :class:`UntwineError` when something other than a regular file (or
    nothing) is there.
    """
    path = Path(path)
    target = path.resolve() if path.is_symlink() else path
    try:
        mode = target.stat().st_mode
    except FileNotFoundError:
        return target
    except OSError as exc:
        raise UntwineError(f"cannot write {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        raise UntwineError(
            f"{path}: is a {_kind(mode)}, not a regular file; refusing to replace it"
        )
    return target


def _creatable(folder: Path, what: Path) -> None:
    """``folder`` is a writable directory, or can be made in one."""
    p = folder
    while not p.exists():
        if p.is_symlink():  # a dangling link
            raise UntwineError(f"cannot write {what}: {p} is a broken symbolic link")
        if p.parent == p:
            break
        p = p.parent
    if not p.is_dir():
        raise UntwineError(f"cannot write {what}: {p} is not a directory")
    if not os.access(p, os.W_OK | os.X_OK):
        raise UntwineError(f"cannot write {what}: {p} is not writable")


def check_destination(path: str | Path) -> Path:
    """Fail now, with one line, where writing the file ``path`` later would fail.

    Returns the file that will be written (symbolic links followed).
    """
    target = output_target(path)
    _creatable(target.parent, Path(path))
    if target.exists() and not os.access(target, os.W_OK):
        raise UntwineError(f"cannot write {path}: the file is not writable")
    return target


def check_folder(path: str | Path) -> Path:
    """Fail now, with one line, where files cannot be written into the folder ``path``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UntwineError(f"{path}: exists and is not a directory")
    _creatable(path, path)
    return path


@contextmanager
def atomic_write(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` whole.

    The folder is created when missing. Any failure removes the temporary file;
    an ``OSError`` becomes one clear :class:`UntwineError`, and so does a path
    that holds something other than a regular file.
    """
    shown = Path(path)
    path = output_target(shown)
    # the suffix stays last, so writers that choose the format by it still can
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # as open() would make it (some writers use 0600)
        output_target(shown)  # nothing else appeared there meanwhile
        os.replace(tmp, path)
    except OSError as exc:
        raise UntwineError(f"cannot write {shown}: {exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            tmp.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_json_atomic(path: str | Path, doc: Any, indent: int = 1) -> None:
    """Write ``doc`` as JSON through :func:`atomic_write`."""
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=indent))


def jsonable(x: Any) -> Any:
    """``x`` with numpy arrays and scalars turned into lists and Python numbers, and dict
    keys into strings, so that :func:`json.dumps` takes it."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def read_json_file(path: str | Path, what: str, max_bytes: int = 1 << 20) -> Any:
    """The JSON document in ``path`` (a ``what``: "part file", ...), with one clear
    :class:`UntwineError` for a missing, oversized, unreadable or absurdly nested file."""
    p = Path(path)
    if not p.is_file():
        raise UntwineError(f"{what} {str(p)!r} not found")
    try:
        if p.stat().st_size > max_bytes:
            raise UntwineError(f"{what} {str(p)!r} is larger than {max_bytes >> 10} KiB")
        return json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UntwineError(f"{what} {str(p)!r} is not valid JSON: {exc}") from None
    except RecursionError:
        raise UntwineError(f"{what} {str(p)!r} is nested too deeply") from None


def save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Write a matplotlib figure to ``path`` as PNG (whatever its suffix), atomically, and
    close the figure."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        with atomic_write(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return path
