"""Writing files so that a crash or a kill never leaves half of one behind.

Everything untwine writes for keeps (JSON logs, manifests, dataset shards,
checkpoints, pictures) goes through :func:`atomic_write`: the data go to a
hidden temporary file beside the target, are flushed to disk, and the file is
renamed over the target in one step, so readers see the old file or the new
one, never a mix. Like :mod:`untwine.errors` this module imports nothing else
of untwine, so ``untwine.vision`` may use it on a robot PC.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from untwine.errors import UntwineError


@contextmanager
def atomic_write(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` whole.

    The folder is created when missing. Any failure removes the temporary file;
    an ``OSError`` becomes one clear :class:`UntwineError`.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # as open() would make it (some writers use 0600)
        os.replace(tmp, path)
    except OSError as exc:
        raise UntwineError(f"cannot write {path}: {exc}") from None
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
