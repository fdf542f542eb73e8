"""Run benchmark episodes in worker processes or as Ray tasks; keep what finished.

Every finished episode is written to the JSON log at once (atomically: a
temporary file renamed into place), so an interrupted run loses only the
episodes in flight, and ``--resume`` runs only the missing ones. Results do
not depend on the backend or the worker count: each episode seeds its own
cell and policy.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from untwine.bench.metrics import AttemptRecord, compute_metrics
from untwine.bench.tasks import EpisodeSpec, run_episode
from untwine.errors import UntwineError

BACKENDS = ("local", "ray")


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
            "episodes": len(valid),
            "invalid_episodes": len(eps) - len(valid),
        }
        row.update(m.to_dict())
        decisions = sorted(r.compute_s for r in records)
        row["decision_ms_median"] = 1e3 * decisions[len(decisions) // 2] if decisions else 0.0
        rows.append(row)
    return rows


def load_run(path: Path) -> BenchRun:
    """A run from its JSON log, to resume it."""
    try:
        doc = json.loads(Path(path).read_text())
        config = doc["config"]
        specs = [EpisodeSpec(**s) for s in config["episodes"]]
    except FileNotFoundError:
        raise UntwineError(f"{path}: no such benchmark log to resume") from None
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise UntwineError(f"{path}: not a benchmark log of untwine ({exc})") from None
    run = BenchRun(config, specs)
    for e in doc.get("episodes", []):
        key = e.get("key")
        if key is None:
            continue
        attempts = [a for a in doc.get("attempts", []) if a.get("episode") == key]
        run.episodes[key] = dict(e, attempts=attempts)
    return run


def execute(
    run: BenchRun,
    workers: int = 2,
    backend: str = "local",
    ray_address: str | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    fn: Callable[[Any], dict[str, Any]] = run_episode,
) -> None:
    """Run the missing episodes; ``on_done`` sees each result as it arrives.

    ``fn`` runs one spec and returns its JSON-ready result with the spec's
    ``key`` (default: a benchmark episode; data collection passes its own).
    It must be a module-level function so that worker processes can import it.

    KeyboardInterrupt propagates after the finished episodes were handed to
    ``on_done``; episodes in flight are abandoned.
    """
    todo = run.missing
    if not todo:
        return

    def finish(result: dict[str, Any]) -> None:
        run.episodes[result["key"]] = result
        if on_done is not None:
            on_done(result)

    if backend == "ray":
        _execute_ray(todo, ray_address, finish, fn)
    elif backend == "local":
        if workers <= 1:
            for spec in todo:
                finish(fn(spec))
        else:
            _execute_pool(todo, workers, finish, fn)
    else:
        raise UntwineError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")


def _execute_pool(
    todo: list[Any],
    workers: int,
    finish: Callable[[dict[str, Any]], None],
    fn: Callable[[Any], dict[str, Any]] = run_episode,
) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no inherited OpenGL or thread state
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    pending: set[Future] = set()
    try:
        for spec in todo:
            pending.add(pool.submit(fn, spec))
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    result = f.result()
                except BrokenProcessPool:
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise UntwineError(
                        "a worker process crashed (killed, or a fault in native code); the "
                        "finished episodes are kept: run again with --resume"
                    ) from None
                finish(result)
    except KeyboardInterrupt:
        for f in pending:
            f.cancel()
        pool.shutdown(wait=False, cancel_futures=True)
        for p in list(getattr(pool, "_processes", {}).values()):
            p.terminate()
        raise
    pool.shutdown(wait=True)


def _execute_ray(
    todo: list[Any],
    address: str | None,
    finish: Callable[[dict[str, Any]], None],
    fn: Callable[[Any], dict[str, Any]] = run_episode,
) -> None:
    try:
        import ray
    except ImportError:
        raise UntwineError("the ray backend needs Ray: pip install 'untwine[ray]'") from None
    started = False
    if not ray.is_initialized():
        try:
            ray.init(
                address=address,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise UntwineError(f"cannot reach the Ray cluster at {address}: {exc}") from None
        started = True
    try:
        remote = ray.remote(num_cpus=1)(fn)
        refs = [remote.remote(s) for s in todo]
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            for r in ready:
                finish(ray.get(r))
    except KeyboardInterrupt:
        for r in refs:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
