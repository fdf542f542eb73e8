"""Named policies: ``act(observation) -> Action | None``, one registry for all.

>>> from untwine.policies import make_policy, policy_names
>>> policy = make_policy("fge")
>>> action = policy.act(observation)        # None: nothing graspable
>>> policy.last.maps["graspability"]         # what it looked at

A policy that needs the full simulator state (the supervisor) says so with
``needs_state = True``; the runner then passes the cell to ``act``.
"""

from __future__ import annotations

from collections.abc import Callable

from untwine.errors import UntwineError
from untwine.policies.base import Decision, Policy

_REGISTRY: dict[str, Callable[..., Policy]] = {}
_DOCS: dict[str, str] = {}


def register(name: str, doc: str = "") -> Callable[[Callable[..., Policy]], Callable[..., Policy]]:
    """Class decorator: make a policy available under ``name``."""

    def deco(factory: Callable[..., Policy]) -> Callable[..., Policy]:
        if name in _REGISTRY:
            raise ValueError(f"policy {name!r} registered twice")
        _REGISTRY[name] = factory
        _DOCS[name] = doc or (factory.__doc__ or "").strip().splitlines()[0]
        return factory

    return deco


def _load_builtin() -> None:
    # importing the modules registers their policies (none imports torch or MuJoCo at load)
    from untwine.oracle import policy as _oracle  # noqa: F401
    from untwine.policies import analytic, learned  # noqa: F401


def policy_names() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def policy_doc(name: str) -> str:
    _load_builtin()
    return _DOCS.get(name, "")


def make_policy(name: str, **kwargs: object) -> Policy:
    """A fresh policy by name; an unknown name lists the known ones."""
    _load_builtin()
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise UntwineError(
            f"unknown policy {name!r}; known policies: {', '.join(sorted(_REGISTRY))}"
        ) from None
    return factory(**kwargs)


__all__ = ["Decision", "Policy", "make_policy", "policy_doc", "policy_names", "register"]
