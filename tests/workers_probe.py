"""A module-level task for worker-process tests (spawned workers import it by name)."""

from __future__ import annotations

import os
import sys
from typing import Any


def torch_after_preload(item: Any) -> dict[str, Any]:
    from untwine.runs import preload_torch

    preload_torch()
    return {"key": item, "torch": "torch" in sys.modules, "pid": os.getpid()}
