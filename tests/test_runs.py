"""Worker processes: torch is imported up front only when a run's items need it."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

from untwine.policies.registry import needs_torch, policy_names
from untwine.runs import RunOptions, execute

sys.path.insert(0, str(Path(__file__).parent))
from workers_probe import torch_after_preload  # noqa: E402


@dataclasses.dataclass
class _Plan:
    items: list[str]
    episodes: dict = dataclasses.field(default_factory=dict)

    @property
    def missing(self) -> list[str]:
        return self.items


def test_only_learned_policies_need_torch() -> None:
    learned = {n for n in policy_names() if needs_torch(n)}
    assert learned == {
        "picknet", "pd", "pdp", "pd_r", "pdp_r", "asp_im", "asp_fm", "asp_fm_r", "circle_a",
        "ours_a",
    }  # fmt: skip
    assert needs_torch("no_such_policy")  # unknown: preload, to be safe


@pytest.mark.parametrize("torch", [True, False])
def test_pool_workers_preload_torch_only_when_asked(torch: bool) -> None:
    results: list[dict] = []
    options = RunOptions(workers=2, progress=False, torch=torch)
    execute(_Plan(["a", "b"]), torch_after_preload, options, on_done=results.append)
    assert sorted(r["key"] for r in results) == ["a", "b"]
    assert all(r["torch"] is torch for r in results)
