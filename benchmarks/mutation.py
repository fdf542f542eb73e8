"""Mutation testing of the core modules with mutmut (``make mutation``; not part of ``make test``).

Each module is mutated in a scratch copy of the repository (``src``, ``tests``,
``pyproject.toml`` and a generated ``setup.cfg``) under ``--work``, and only its
fast relevant tests run against each mutant, one worker at a time, so that a
run stays feasible on a two-core machine (an hour or more for all modules;
``--children 2`` tests two mutants at once on an otherwise idle machine).
The scratch folders keep mutmut's results: a second run re-tests only what
changed, and ``mutmut results`` / ``mutmut show NAME`` inside a module's folder
list and print its surviving mutants.

    .venv/bin/python benchmarks/mutation.py                       # every module
    .venv/bin/python benchmarks/mutation.py bench/metrics.py      # one module
    .venv/bin/python benchmarks/mutation.py --work DIR --fresh    # start over

It prints the score per module (killed / mutants, timeouts count as killed) and
writes ``scores.json`` into ``--work``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MODULES: dict[str, list[str]] = {
    "bench/metrics.py": ["tests/test_metrics.py"],
    "oracle/supervisor.py": ["tests/test_oracle.py"],
    "policies/base.py": [
        "tests/test_policy_base.py",
        "tests/test_learned_policies.py",
        "tests/test_policies.py",
        "tests/test_oracle.py::test_oracle_pdp_drops_where_rule_d_would_lift_and_picks_after_three_drops",
    ],
    "vision/fge.py": ["tests/test_fge.py"],
    "vision/topology.py": ["tests/test_topology.py"],
    "vision/emap.py": ["tests/test_emap.py"],
    "oracle/crossings.py": ["tests/test_crossings.py", "tests/test_oracle.py"],
    "vision/refine.py": ["tests/test_refine.py"],
    "sim/primitives/helix.py": ["tests/test_helix.py"],
    "learn/asp.py": ["tests/test_asp.py"],
    "policies/closed_loop.py": ["tests/test_closed_loop.py"],
}
"""Module (under src/untwine) -> the tests that run against its mutants."""

KILLED = ("killed", "timeout", "caught by type check")


def _setup_cfg(module: str, tests: list[str]) -> str:
    lines = [
        "[mutmut]",
        "source_paths = src",
        f"only_mutate = src/untwine/{module}",
        "pytest_add_cli_args_test_selection =",
        *(f"    {t}" for t in tests),
        "pytest_add_cli_args =",
        "    -p",
        "    no:cacheprovider",
        "    -x",
        # conftest imports torch, which is not safe to fork from a process that ran tests
        "process_isolation = forkserver",
        "",
    ]
    return "\n".join(lines)


def _scratch(work: Path, module: str, tests: list[str], fresh: bool) -> Path:
    """A copy of the repository for one module (kept between runs unless ``fresh``)."""
    d = work / module.replace("/", "_").removesuffix(".py")
    if fresh and d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True, exist_ok=True)
    for name in ("src", "tests"):
        shutil.copytree(
            ROOT / name,
            d / name,
            dirs_exist_ok=True,
            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"),
        )
    shutil.copy2(ROOT / "pyproject.toml", d / "pyproject.toml")
    (d / "setup.cfg").write_text(_setup_cfg(module, tests))
    return d


def _counts(d: Path) -> dict[str, int]:
    """Mutant statuses of the last run in ``d``, from ``mutmut results --all``."""
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"],
        cwd=d,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    counts: dict[str, int] = {}
    for line in out.splitlines():
        if ": " in line:
            status = line.rsplit(": ", 1)[1].strip()
            counts[status] = counts.get(status, 0) + 1
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"modules to mutate (default all: {list(MODULES)})")
    ap.add_argument("--work", type=Path, default=ROOT / "build" / "mutation")
    ap.add_argument("--fresh", action="store_true", help="forget earlier results")
    ap.add_argument("--children", type=int, default=1, help="mutants tested at once (default 1)")
    args = ap.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        print(f"error: unknown module {unknown[0]!r}; known: {', '.join(MODULES)}", file=sys.stderr)
        return 2
    scores: dict[str, dict] = {}
    path = args.work / "scores.json"
    if path.exists():
        scores = json.loads(path.read_text())
    for module in args.modules or list(MODULES):
        d = _scratch(args.work, module, MODULES[module], args.fresh)
        t0 = time.perf_counter()
        run = subprocess.run(
            [sys.executable, "-m", "mutmut", "run", "--max-children", str(args.children)], cwd=d
        )
        counts = _counts(d)
        total = sum(counts.values())
        killed = sum(counts.get(k, 0) for k in KILLED)
        scores[module] = {
            "killed": killed,
            "mutants": total,
            "score": killed / total if total else None,
            "statuses": counts,
            "minutes": round((time.perf_counter() - t0) / 60, 1),
            "exit": run.returncode,
        }
        args.work.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(scores, indent=2) + "\n")
        pct = f"{100 * killed / total:.0f}%" if total else "-"
        print(f"{module}: {killed}/{total} killed ({pct}) {counts}", flush=True)
    print("\nmodule                 killed/mutants  score")
    for module, s in scores.items():
        pct = f"{100 * s['score']:.0f}%" if s["score"] is not None else "-"
        print(f"{module:22} {s['killed']:>6}/{s['mutants']:<7}  {pct}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
