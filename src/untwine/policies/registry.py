"""The registry of named policies: a plain table, loaded lazily by name.

A leaf module: it imports no policy (and so neither torch nor MuJoCo) until
one is asked for by name. Add a policy by adding a line here that names its
class as ``"module:Class"`` with a one-line description.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from untwine.errors import UntwineError

if TYPE_CHECKING:
    from untwine.policies.base import Policy

POLICIES: dict[str, tuple[str, str]] = {
    "random": (
        "untwine.policies.analytic:RandomPolicy",
        "a random FGE candidate, picked (the floor of every table)",
    ),
    "fge": (
        "untwine.policies.analytic:FGEPolicy",
        "the top-ranked FGE grasp, picked (the thesis's Graspability baseline)",
    ),
    "fge_r": (
        "untwine.policies.analytic:FGERecoveryPolicy",
        "fge weighing each pick: several parts on the wrist go back into the bin",
    ),
    "emap": (
        "untwine.policies.analytic:EmapPolicy",
        "the chapter-2 entanglement-avoiding grasp, picked",
    ),
    "oracle": (
        "untwine.policies.oracle:OraclePolicy",
        "the full-state algorithmic supervisor of 3.4.1 (upper bound, sim only)",
    ),
    "oracle_pull": (
        "untwine.policies.oracle:OraclePullPolicy",
        "the supervisor, pulling whenever every part is tangled and a direction frees one",
    ),
    "oracle_pdp": (
        "untwine.policies.oracle:OraclePDPPolicy",
        "the supervisor with the buffer bin: drop where rule (d) would lift a tangled part",
    ),
    "picknet": (
        "untwine.policies.learned:PickNetPolicy",
        "PickMap's best pixel, FGE's orientation there, picked (table 3.3)",
    ),
    "pd": (
        "untwine.policies.learned:PDPolicy",
        "PickNet with dropping into the buffer bin (table 3.4)",
    ),
    "pdp": (
        "untwine.policies.learned:PDPPolicy",
        "PickNet, dropping and PullNet's pulling in the buffer bin (fig. 3.2)",
    ),
    "pd_r": (
        "untwine.policies.learned:PDRecoveryPolicy",
        "pd weighing each pick: several parts on the wrist are dropped into the buffer bin",
    ),
    "pdp_r": (
        "untwine.policies.learned:PDPRecoveryPolicy",
        "pdp weighing each pick: several parts on the wrist are dropped into the buffer bin",
    ),
    "dl": (
        "untwine.policies.harness:DLPolicy",
        "harnesses: the top FGE grasp, lifted directly (a_dl; table 4.4's DL)",
    ),
    "tfs": (
        "untwine.policies.harness:TFSPolicy",
        "harnesses: the top FGE grasp with two helix turns and a spin (a_tfs; TFS)",
    ),
    "rand": (
        "untwine.policies.harness:RandomActionPolicy",
        "harnesses: the top FGE grasp with a random action of table 4.1 (RAND)",
    ),
    "asp_im": (
        "untwine.policies.learned:ASPInitialPolicy",
        "harnesses: ASPNet's initial model (round 0 of active learning) deciding (Ours-IM)",
    ),
    "asp_fm": (
        "untwine.policies.learned:ASPNetPolicy",
        "harnesses: ASPNet's scores and action-grasp inference (Ours-FM, 4.3)",
    ),
    "asp_fm_r": (
        "untwine.policies.learned:ASPRecoveryPolicy",
        "harnesses: asp_fm, putting a load of several harnesses back (Ours-FM-R, 4.4.4)",
    ),
    "lift_g": (
        "untwine.policies.harness:LiftGPolicy",
        "harnesses: the top FGE grasp, lifted and transported, no feedback (Lift-G, table 5.1)",
    ),
    "circle_a": (
        "untwine.policies.learned:CircleAPolicy",
        "harnesses: ASPNet's lowest-complexity grasp with its helix, no feedback (Circle-A)",
    ),
    "ours_g": (
        "untwine.policies.closed_loop:OursGPolicy",
        "harnesses: the top FGE grasp in the closed loop of algorithm 3, tuned online (Ours-G)",
    ),
    "ours_a": (
        "untwine.policies.learned:OursAPolicy",
        "harnesses: ASPNet's lowest-complexity grasp in the closed loop, tuned online (Ours-A)",
    ),
}
"""name -> ("module:Class", one-line description)."""
HARNESS_POLICIES: tuple[str, ...] = (
    "asp_fm",
    "asp_fm_r",
    "asp_im",
    "circle_a",
    "dl",
    "lift_g",
    "ours_a",
    "ours_g",
    "rand",
    "tfs",
)
"""Policies whose actions are table 4.1's harness actions (chapter 4); the others pick,
drop and pull rigid parts (chapters 2-3)."""


def policy_names() -> list[str]:
    return sorted(POLICIES)


def policy_doc(name: str) -> str:
    return POLICIES[name][1] if name in POLICIES else ""


def policy_class(name: str) -> type[Policy]:
    """The class behind ``name``; an unknown name lists the known ones."""
    try:
        target = POLICIES[name][0]
    except KeyError:
        raise UntwineError(
            f"unknown policy {name!r}; known policies: {', '.join(policy_names())}"
        ) from None
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)


def needs_torch(name: str) -> bool:
    """Whether policy ``name`` runs a network (imports torch); unknown names count as yes."""
    return POLICIES.get(name, ("untwine.policies.learned:",))[0].startswith(
        "untwine.policies.learned:"
    )


def make_policy(name: str, **kwargs: Any) -> Policy:
    """A fresh policy by name; an unknown name lists the known ones."""
    return policy_class(name)(**kwargs)
