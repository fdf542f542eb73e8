"""Named policies behind one protocol: ``act(observation) -> Action | None``.

>>> from untwine.policies import make_policy, policy_names
>>> policy = make_policy("fge")
>>> action = policy.act(observation)        # None: nothing graspable
>>> policy.last.maps["graspability"]         # what it looked at

:class:`~untwine.policies.base.Policy` is the protocol the episode loop
drives; :mod:`untwine.policies.registry` finds policies by name and imports
each one only when it is asked for. A policy that needs the full simulator
state (the supervisor) says so with ``needs_state = True``; the loop then
passes the cell to ``act``.
"""

from __future__ import annotations

from untwine.policies.base import Decision, Policy
from untwine.policies.registry import make_policy, policy_doc, policy_names

__all__ = ["Decision", "Policy", "make_policy", "policy_doc", "policy_names"]
