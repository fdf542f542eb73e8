"""A benchmark run: its configuration, its episodes, the finished ones, its JSON log.

Every finished episode is written to the JSON log at once (atomically: a
temporary file renamed into place), so an interrupted run loses only the
episodes in flight, and ``--resume`` runs only the missing ones. The episodes
run through :func:`untwine.runs.execute` (worker processes or Ray).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from untwine.bench.metrics import compute_metrics
from untwine.bench.tasks import TASKS, EpisodeSpec, part_name
from untwine.cell import AttemptRecord
from untwine.errors import UntwineError


@dataclass
class BenchRun:
    """The resolved configuration, the episodes to run and the ones finished."""

    config: dict[str, Any]
    specs: list[EpisodeSpec]
    episodes: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def missing(self) -> list[EpisodeSpec]:
        return [s for s in self.specs if s.key not in self.episodes]

    def document(self) -> dict[str, Any]:
        done = [self.episodes[s.key] for s in self.specs if s.key in self.episodes]
        attempts = [
            dict(a, policy=e["spec"]["policy"], shape=e["spec"]["shape"], task=e["spec"]["task"])
            for e in done
            if e["valid"]
            for a in e["attempts"]
        ]
        return {
            "results": summarise(done),
            "attempts": attempts,
            "episodes": [{k: v for k, v in e.items() if k != "attempts"} for e in done],
            "config": self.config,
            "complete": not self.missing,
        }


def summarise(episodes: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row of metrics per (policy, task, shape), valid episodes only."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for e in episodes:
        s = e["spec"]
        groups.setdefault((s["policy"], s["task"], s["shape"]), []).append(e)
    rows = []
    for (policy, task, shape), eps in groups.items():
        valid = [e for e in eps if e["valid"]]
        records = [AttemptRecord.from_dict(a) for e in valid for a in e["attempts"]]
        m = compute_metrics(records, sum(e["parts_at_start"] for e in valid))
        row = {
            "policy": policy,
            "task": task,
            "shape": shape,
            "parts": eps[0]["spec"]["n_parts"],
            "name": part_name(shape, eps),
            "episodes": len(valid),
            "invalid_episodes": len(eps) - len(valid),
        }
        row.update(m.to_dict())
        decisions = sorted(r.compute_s for r in records)
        row["decision_ms_median"] = 1e3 * decisions[len(decisions) // 2] if decisions else 0.0
        rows.append(row)
    return rows


def load_run(path: Path) -> BenchRun:
    """A run from its JSON log, to resume it; a hand-edited or foreign file fails here,
    with one line, before any episode runs."""
    path = Path(path)
    if path.is_dir():
        raise UntwineError(f"{path}: is a directory, not a benchmark log")
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise UntwineError(f"{path}: no such benchmark log to resume") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise UntwineError(f"{path}: not a benchmark log of untwine ({exc})") from None
    try:
        config = doc["config"]
        specs = [EpisodeSpec(**s) for s in config["episodes"]]
        if config["task"] not in TASKS:
            raise ValueError(f"unknown task {config['task']!r}")
        run = BenchRun(config, specs)
        keys = {s.key for s in specs}
        attempts: dict[str, list[dict[str, Any]]] = {}
        for a in doc.get("attempts", []):
            attempts.setdefault(a["episode"], []).append(a)
        for e in doc.get("episodes", []):
            if e["key"] not in keys:
                raise ValueError(f"episode {e['key']!r} is not in the plan")
            run.episodes[e["key"]] = dict(e, attempts=attempts.get(e["key"], []))
        summarise(run.episodes.values())  # every entry the tables need is there and sane
    except (KeyError, TypeError, ValueError, AttributeError, UntwineError) as exc:
        raise UntwineError(f"{path}: not a benchmark log of untwine ({_what(exc)})") from None
    return run


def _what(exc: Exception) -> str:
    return f"missing {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
