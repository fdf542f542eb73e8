"""The checkpoint format: safetensors files that are enough to rebuild a network.

A checkpoint holds the weights as ``model.<name>`` tensors and, under the
metadata key ``untwine``, a JSON document with the network ``kind``,
``backbone``, ``stages``, input ``size``, (PickNet) ``decision_head`` (absent: False,
the weights trained before the head existed) and the training history. A resumable
checkpoint (``last.safetensors``) adds the optimizer state as ``opt.<param
id>.<name>`` tensors and its scalars under ``optimizer`` in the metadata.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from untwine.errors import UntwineError
from untwine.files import atomic_write
from untwine.learn.nets import make_network, pick_device


def state_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"opt.{pid}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(pid), {})[k] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def restore_optimizer(
    opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict
) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith("opt."):
            _, pid, k = key.split(".", 2)
            state.setdefault(int(pid), {})[k] = v
    for pid, extra in meta.get("scalars", {}).items():
        state.setdefault(int(pid), {}).update(extra)
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def model_state(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The network's ``state_dict`` from a checkpoint's tensors (the ``model.`` ones)."""
    return {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}


def has_decision_head(meta: dict[str, Any]) -> bool:
    """Whether a checkpoint's PickNet has the pick-or-separate head."""
    return bool(meta.get("decision_head", False))


def save_checkpoint(
    path: Path,
    model: torch.nn.Module,
    meta: dict[str, Any],
    opt: torch.optim.Optimizer | None = None,
) -> None:
    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    meta = dict(meta)
    if opt is not None:
        t, m = state_tensors(opt)
        tensors.update(t)
        meta["optimizer"] = m
    with atomic_write(path) as tmp:
        save_file(tensors, str(tmp), metadata={"untwine": json.dumps(meta)})


def read_checkpoint(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise UntwineError(f"{path}: no such checkpoint")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = json.loads((f.metadata() or {}).get("untwine", "{}"))
        tensors = load_file(str(path))
    except Exception as exc:  # safetensors raises its own error types
        raise UntwineError(f"{path}: not a readable safetensors checkpoint ({exc})") from None
    if "kind" not in meta:
        raise UntwineError(f"{path}: not an untwine checkpoint (no metadata)")
    return tensors, meta


def load_network(
    path: Path, device: str = "cpu", kind: str | None = None
) -> tuple[torch.nn.Module, dict[str, Any]]:
    """A network in eval mode from a checkpoint, and the checkpoint's metadata.

    ``kind`` ("picknet" or "pullnet"): the network the caller needs; weights of
    the other kind fail here, with one line, instead of inside a policy later.
    """
    tensors, meta = read_checkpoint(path)
    if kind is not None and meta["kind"] != kind:
        raise UntwineError(f"{path}: holds {meta['kind']} weights, not {kind} weights")
    try:
        model = make_network(
            meta["kind"], meta["backbone"], int(meta["stages"]), has_decision_head(meta)
        )
        model.load_state_dict(model_state(tensors))
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UntwineError(f"{path}: weights do not fit the network they name ({first})") from None
    model.to(pick_device(device)).eval()
    return model, meta
