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

``--recheck`` re-tests only the survivors of the last run (and the mutants it did not
reach, when it was stopped) against the tests as they are now (after new tests were
written for them), without mutmut: each such mutant's change is applied to a fresh copy
of ``src`` and the module's tests run on it, fastest first, stopping at the first failure
(two mutants at a time with ``--children 2``). A mutant of a line that has changed since
does not apply and leaves the count. It prints what still survives and records the new
score under ``recheck`` in ``scores.json``.

    .venv/bin/python benchmarks/mutation.py vision/fge.py --work DIR --recheck

``--sample N`` tests a seeded random sample of N of a module's mutants (with mutmut, in its
scratch folder) and reports the killed share with a 95 % (Wilson) interval, for a module
whose every mutant runs minutes of simulation (``sim/primitives/regrasp.py``: about three
hours for all of them on two cores; ``SAMPLED`` names it, so that it is sampled unless
``--full``). ``--recheck`` afterwards re-tests the sample's survivors only.

    .venv/bin/python benchmarks/mutation.py sim/primitives/regrasp.py --work DIR --sample 60
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MODULES: dict[str, list[str]] = {
    "bench/metrics.py": [
        "tests/test_metrics.py",
        "tests/test_loop_tasks.py::test_primitives_and_failure_modes_are_counted_per_attempt",
        "tests/test_loop_tasks.py::test_table_5_1_and_5_3_figures",
    ],
    "oracle/supervisor.py": ["tests/test_oracle.py"],
    "policies/base.py": [
        "tests/test_policy_base.py",
        "tests/test_learned_policies.py",
        "tests/test_policies.py",
        "tests/test_oracle.py::test_oracle_pdp_drops_where_rule_d_would_lift_and_picks_after_three_drops",
    ],
    "policies/learned.py": [
        "tests/test_learned_policies.py",
        "tests/test_policies.py",
        "tests/test_harness_policies.py",
        "tests/test_loop_policies.py",
    ],
    "vision/fge.py": ["tests/test_fge.py", "tests/test_first_grasp.py"],
    "vision/topology.py": ["tests/test_topology.py"],
    "vision/emap.py": ["tests/test_emap.py"],
    "oracle/crossings.py": ["tests/test_crossings.py", "tests/test_oracle.py"],
    "vision/refine.py": ["tests/test_refine.py"],
    "sim/primitives/helix.py": ["tests/test_helix.py"],
    "sim/primitives/swing.py": ["tests/test_swing.py"],
    "sim/arm.py": [
        "tests/test_arms.py",
        "tests/test_swing.py::test_the_thesis_swing_stays_within_the_limits_and_takes_the_time_omega_gives",
        "tests/test_swing.py::test_a_swing_stops_at_the_joint_limits_and_a_bilateral_one_goes_both_ways",
    ],
    "sim/primitives/regrasp.py": [
        "tests/test_regrasp.py",
        "tests/test_closed_loop_sim.py::test_a_flat_lift_regrasps_before_the_transport",
    ],
    "cell.py": [
        "tests/test_seam.py",
        "tests/test_closed_loop.py",
        "tests/test_loop_policies.py",
        "tests/test_episode.py",
        "tests/test_policy_base.py",
        "tests/test_harness_policies.py",
    ],
    "learn/asp.py": ["tests/test_asp.py"],
    "policies/closed_loop.py": [
        "tests/test_closed_loop.py",
        "tests/test_loop_policies.py",
        "tests/test_harness_policies.py",
    ],
}
"""Module (under src/untwine) -> the tests that run against its mutants."""

SAMPLED: dict[str, int] = {"sim/primitives/regrasp.py": 60}
"""Modules tested on a seeded sample of their mutants unless ``--full`` (each of
regrasp.py's 1087 mutants runs up to four simulated regrasps, about 50 s)."""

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
    if fresh:  # an earlier recheck's logs name the mutants of the run forgotten here
        for log in (work / "recheck").glob(f"{d.name}-*.log"):
            log.unlink()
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


def _statuses(d: Path, check: bool = False) -> dict[str, str]:
    """Every mutant of the scratch folder ``d`` and its status (``mutmut results --all``)."""
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"],
        cwd=d, capture_output=True, text=True, check=check,
    ).stdout  # fmt: skip
    return {
        ln.split(":")[0].strip(): ln.rsplit(": ", 1)[1].strip()
        for ln in out.splitlines()
        if ": " in ln
    }


def _sampled(d: Path, names: list[str]) -> list[str]:
    """``names`` within the folder's sample, for a sampled module (all of them otherwise)."""
    sample = d / "sample.txt"
    if not sample.exists():
        return names
    pick = set(sample.read_text().split())
    return [n for n in names if n in pick]


def _counts(d: Path) -> dict[str, int]:
    """Mutant statuses of the last run in ``d`` (of its sample only, for a sampled
    module)."""
    status = _statuses(d, check=True)
    counts: dict[str, int] = {}
    for name in _sampled(d, list(status)):
        counts[status[name]] = counts.get(status[name], 0) + 1
    return counts


def _survivors(d: Path) -> list[str]:
    """The mutants of the last run that survived, that it did not reach (stopped), or that
    no test covered (the module's test list may have grown since)."""
    again = ("survived", "not checked", "no tests")
    return _sampled(d, [n for n, st in _statuses(d).items() if st in again])


def _function_start(source: str, name: str) -> int:
    """Offset of the ``def`` of the function a mutmut mutant name belongs to."""
    fn = name.rsplit("__mutmut_", 1)[0].rsplit(".", 1)[1]
    if fn.startswith("x\u01c1"):  # a method: x<bar>Class<bar>method
        _, cls, meth = fn.split("\u01c1")
        start = source.index(f"class {cls}")
        return source.index(f"def {meth}(", start)
    return source.index(f"def {fn[2:]}(")


def _mutated(source: str, name: str, diff: str) -> str | None:
    """``source`` with the mutant's one-hunk change applied where its function is (mutmut
    shows a method dedented, and its context may start above the ``def``)."""
    body = [ln for ln in diff.splitlines() if ln[:1] in " -+" and ln[:3] not in ("---", "+++")]
    start = _function_start(source, name)
    line_start = source.rfind("\n", 0, start) + 1
    indent = source[line_start:start]
    changed = [ln for ln in body if ln[0] != " "]  # when the context is shown re-indented
    for pad, part in (("", body), (indent, body), ("", changed), (indent, changed)):
        lines = [(ln[0], pad + ln[1:] if ln[1:].strip() else ln[1:]) for ln in part]
        before = "\n".join(t for k, t in lines if k in " -")
        after = "\n".join(t for k, t in lines if k in " +")
        hits = [m.start() for m in re.finditer(re.escape(before), source)]
        if hits:
            at = min(hits, key=lambda h: abs(h - start))
            return source[:at] + after + source[at + len(before) :]
    return None


def _all_mutants(d: Path) -> list[str]:
    """Every mutant name of the scratch folder ``d`` (mutmut generates them on a first run:
    one that asks for a mutant that does not exist stops right after generating)."""
    if not _statuses(d):
        subprocess.run([sys.executable, "-m", "mutmut", "run", "no-such-mutant"], cwd=d,
                       capture_output=True)  # fmt: skip
    return list(_statuses(d))


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, c - h), min(1.0, c + h))


def _sample(work: Path, module: str, n: int, seed: int, children: int, fresh: bool) -> dict:
    """Test a seeded random sample of ``n`` of the module's mutants with mutmut."""
    d = _scratch(work, module, MODULES[module], fresh)
    names = _all_mutants(d)
    if not names:
        raise SystemExit(f"{module}: mutmut generated no mutants in {d}")
    pick = sorted(random.Random(seed).sample(names, min(n, len(names))))
    (d / "sample.txt").write_text("\n".join(pick) + "\n")
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "mutmut", "run", "--max-children", str(children), *pick], cwd=d
    )
    status = _statuses(d)
    counts: dict[str, int] = {}
    for name in pick:
        counts[status.get(name, "missing")] = counts.get(status.get(name, "missing"), 0) + 1
    killed = sum(counts.get(k, 0) for k in KILLED)
    lo, hi = _wilson(killed, len(pick))
    return {
        "sample": len(pick),
        "of": len(names),
        "seed": seed,
        "killed": killed,
        "score": killed / len(pick),
        "interval_95": [round(lo, 3), round(hi, 3)],
        "statuses": counts,
        "minutes": round((time.perf_counter() - t0) / 60, 1),
    }


def _ordered_tests(d: Path, tests: list[str]) -> list[str]:
    """The module's test ids, fastest first (from one timed run of the unmutated code)."""
    report = d / "durations.txt"
    subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=0",
         "--durations-min=0", *tests],
        cwd=d, stdout=report.open("w"), stderr=subprocess.STDOUT, check=False,
    )  # fmt: skip
    took: dict[str, float] = {}
    for line in report.read_text().splitlines():
        m = re.match(r"([0-9.]+)s (setup|call|teardown) +(tests/\S.*?)\s*$", line)
        if m:
            took[m.group(3)] = took.get(m.group(3), 0.0) + float(m.group(1))
    return sorted(took, key=took.__getitem__)


def _fork_pytest(tree: Path, args: list[str], timeout: float) -> int | None:
    """Run pytest on ``tree`` in a forked child (the heavy libraries are imported already,
    untwine is not: the child imports the tree's copy). None when it ran out of time."""
    pid = os.fork()
    if pid == 0:
        code = 3
        try:
            os.chdir(tree)
            sys.path.insert(0, str(tree / "src"))
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            import pytest

            code = int(pytest.main(args))
        finally:
            os._exit(code)
    deadline = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.02)


def _recheck_chunk(job: tuple) -> list[tuple[str, str]]:
    """One worker: each mutant of ``names`` applied in ``tree`` and tested there."""
    tree, module, original, d, names, order, total, offset, log = job
    out: list[tuple[str, str]] = []
    target = tree / "src" / "untwine" / module
    for i, name in enumerate(names):
        if i and i % 10 == 0:
            print(f"  {module}: worker {offset}: {i}/{len(names)} of {total}", flush=True)
        diff = subprocess.run(
            [sys.executable, "-m", "mutmut", "show", name], cwd=d, capture_output=True, text=True
        ).stdout
        mutated = _mutated(original, name, diff)
        if mutated is None:
            out.append((name, "not applied"))
        else:
            target.write_text(mutated)
            code = _fork_pytest(tree, ["-q", "-x", "-p", "no:cacheprovider", *order], 900.0)
            target.write_text(original)
            # a timeout counts as killed, as mutmut counts it; pytest's usage and internal
            # errors (exit codes 2-5) are not a test failing on the mutant
            status = "survived" if code == 0 else "killed" if code in (1, None) else "error"
            out.append((name, status))
        with log.open("a") as f:  # kept: a stopped recheck goes on from here
            f.write(f"{name} {out[-1][1]}\n")
    return out


def _recheck(
    work: Path, module: str, tests: list[str], children: int, only: list[str] | None = None
) -> dict:
    import multiprocessing

    for lib in ("numpy", "scipy.ndimage", "cv2", "torch", "mujoco", "hypothesis", "pytest"):
        with contextlib.suppress(ImportError):  # once here, not per mutant (torch: seconds)
            __import__(lib)
    d = work / module.replace("/", "_").removesuffix(".py")
    names = _survivors(d)
    base = work / "recheck" / d.name
    # what an earlier recheck killed stays killed (tests are only ever added); the
    # survivors are tried again
    earlier: dict[str, str] = {}
    for log in base.parent.glob(f"{d.name}-*.log"):
        for line in log.read_text().splitlines():
            name, status = line.rsplit(" ", 1)
            if status in ("killed", "not applied"):
                earlier[name] = status
    names = [n for n in names if n not in earlier]
    if only:  # a subset: the mutants of these functions (or names containing these)
        names = [n for n in names if any(o in n for o in only)]
    if base.exists():
        shutil.rmtree(base)
    base.mkdir(parents=True)
    for name in ("src", "tests"):
        shutil.copytree(ROOT / name, base / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(ROOT / "pyproject.toml", base / "pyproject.toml")
    order = _ordered_tests(base, tests)
    if not order:  # pytest without test ids would run the whole suite on every mutant
        raise SystemExit(f"{module}: its tests {tests} did not run on the unmutated code")
    # the ids as pytest gets them must pass on the unmutated code (an id it cannot find, a
    # parametrized one cut at a space, would fail every mutant and count it as killed)
    if _fork_pytest(base, ["-q", "-x", "-p", "no:cacheprovider", *order], 900.0) != 0:
        raise SystemExit(f"{module}: its tests do not pass on the unmutated code as ordered")
    original = (ROOT / "src" / "untwine" / module).read_text()
    jobs = []
    for k in range(children):
        tree = base.parent / f"{d.name}-{k}"
        if tree.exists():
            shutil.rmtree(tree)
        shutil.copytree(base, tree)
        log = base.parent / f"{d.name}-{k}-{time.time_ns()}.log"
        jobs.append((tree, module, original, d, names[k::children], order, len(names), k, log))
    results: dict[str, str] = dict(earlier)
    with multiprocessing.get_context("fork").Pool(children) as pool:
        for part in pool.map(_recheck_chunk, jobs):
            results.update(dict(part))
    for name, status in sorted(results.items()):
        if status != "killed":
            print(f"  {status}: {name}")
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"modules to mutate (default all: {list(MODULES)})")
    ap.add_argument("--work", type=Path, default=ROOT / "build" / "mutation")
    ap.add_argument("--fresh", action="store_true", help="forget earlier results")
    ap.add_argument("--children", type=int, default=1, help="mutants tested at once (default 1)")
    ap.add_argument(
        "--only",
        action="append",
        help="with --recheck: only mutants whose name contains this (repeatable)",
    )
    ap.add_argument("--sample", type=int, help="test a seeded random sample of this many mutants")
    ap.add_argument("--seed", type=int, default=0, help="the sample's seed (default 0)")
    ap.add_argument("--full", action="store_true", help=f"every mutant of {list(SAMPLED)} too")
    ap.add_argument(
        "--recheck",
        action="store_true",
        help="re-test the last run's survivors with the current tests",
    )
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
        n_sample = args.sample or (None if args.full else SAMPLED.get(module))
        if n_sample and not args.recheck:
            res = _sample(args.work, module, n_sample, args.seed, max(args.children, 1), args.fresh)
            scores[module] = {"sampled": res}
            args.work.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(scores, indent=2) + "\n")
            lo, hi = res["interval_95"]
            share = f"{100 * res['score']:.0f}%, 95% interval {100 * lo:.0f}-{100 * hi:.0f}%"
            print(f"{module}: {res['killed']}/{res['sample']} of a sample of {res['of']} mutants "
                  f"killed ({share}) {res['statuses']}", flush=True)  # fmt: skip
            continue
        if args.recheck:
            d = args.work / module.replace("/", "_").removesuffix(".py")
            if not (d / "mutants").exists():
                print(f"{module}: no earlier run in {args.work}", file=sys.stderr)
                continue
            t0 = time.perf_counter()
            counts = _counts(d)
            res = _recheck(args.work, module, MODULES[module], max(args.children, 1), args.only)
            gone = sum(v == "not applied" for v in res.values())
            killed = sum(counts.get(k, 0) for k in KILLED) + sum(
                v == "killed" for v in res.values()
            )
            total = sum(counts.values()) - gone
            scores.setdefault(module, {})["recheck"] = {
                "killed": killed,
                "mutants": total,
                "score": killed / total,
                "rechecked": len(res),
                "lines_changed_since": gone,
                "still_surviving": sorted(n for n, v in res.items() if v == "survived"),
                "minutes": round((time.perf_counter() - t0) / 60, 1),
            }
            args.work.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(scores, indent=2) + "\n")
            pct = f"{100 * killed / total:.0f}%"
            print(f"{module}: {killed}/{total} killed after the recheck ({pct}; {gone} mutants of "
                  "changed lines left out)", flush=True)  # fmt: skip
            continue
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
        s = s.get("recheck", s.get("sampled", s))  # the recheck's score where there is one
        pct = f"{100 * s['score']:.0f}%" if s.get("score") is not None else "-"
        n = s.get("mutants", s.get("sample"))
        print(f"{module:22} {s['killed']:>6}/{n:<7}  {pct}" + (" (sample)" if "of" in s else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
