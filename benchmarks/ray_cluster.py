"""A two-node Ray cluster on this machine: collection and benchmark give the local results.

    python benchmarks/ray_cluster.py [--shapes u_bolt,s_hook] [--parts 10] [--episodes 1]
                                     [--bench-parts 6] [--bench-episodes 2] [--cpus 1]

Starts a Ray head (``ray start --head``) and a second node (``ray start --address``),
each with ``--cpus`` CPUs, in their own temporary folder under /tmp and without this
checkout on their ``PYTHONPATH`` (so the nodes' Python would import whatever ``untwine``
it has installed: untwine ships the driver's own code to them). Then runs, as the real
command line, ``untwine collect`` locally (``--workers 2``) and with ``--backend ray
--ray-address`` on the cluster, and compares the shards array for array; the same for
``untwine bench --task empty`` (per-attempt records and per-episode metrics). Prints
wall and CPU time of each run and which nodes ran the tasks. The cluster's processes are
ended at the end by their process ids (``ray stop`` would end every Ray on the machine).
Exit status 1 when a result differs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
RAY = str(Path(PY).with_name("ray"))
NODE_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"MUJOCO_GL": "egl"}
DRIVER_ENV = NODE_ENV | {"PYTHONPATH": str(ROOT / "src")}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Cluster:
    """A head and a second node on this machine, ended by process id."""

    def __init__(self, cpus: int, log_dir: Path) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix="untwine-ray-", dir="/tmp"))
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen] = []
        common = ["--num-cpus", str(cpus), "--block", "--disable-usage-stats"]
        self._start(
            "head",
            [RAY, "start", "--head", "--port", str(self.port), "--temp-dir", str(self.tmp)]
            + ["--include-dashboard", "false", *common],
        )
        self._wait_nodes(1)
        self._start("node", [RAY, "start", "--address", self.address, *common])
        self._wait_nodes(2)

    def _start(self, name: str, cmd: list[str]) -> None:
        log = open(self.log_dir / f"ray-{name}.log", "w")  # noqa: SIM115 (kept open)
        self.procs.append(
            subprocess.Popen(
                cmd,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=NODE_ENV,
                cwd="/tmp",
                start_new_session=True,
            )
        )

    def nodes(self) -> int:
        r = subprocess.run(
            [RAY, "status", "--address", self.address],
            capture_output=True,
            text=True,
            env=NODE_ENV,
            timeout=60,
        )
        active = r.stdout.split("Active:")[-1].split("Pending:")[0]
        return sum(1 for line in active.splitlines() if "node_" in line)

    def _wait_nodes(self, n: int, limit_s: float = 120.0) -> None:
        t0 = time.time()
        while time.time() - t0 < limit_s:
            if any(p.poll() is not None for p in self.procs):
                raise SystemExit(f"a ray start ended early: see {self.log_dir}/ray-*.log")
            if self.nodes() >= n:
                return
            time.sleep(2)
        raise SystemExit(f"the cluster has fewer than {n} nodes after {limit_s:.0f} s")

    def stop(self) -> None:
        """SIGTERM to the process groups of the two ``ray start`` commands (each started its
        own session: every Ray process of this cluster is in them), SIGKILL to what is left
        after 20 s."""
        for p in self.procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        t0 = time.time()
        while time.time() - t0 < 20 and self.members():
            time.sleep(0.5)
        left = self.members()
        for p in self.procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
        for p in self.procs:
            p.wait(timeout=10)
        shutil.rmtree(self.tmp, ignore_errors=True)
        print(f"cluster stopped ({len(left)} processes needed SIGKILL); left: {self.members()}")

    def members(self) -> list[int]:
        """Live (not zombie) processes in the sessions of the two ``ray start`` commands."""
        sessions = {p.pid for p in self.procs}
        found = []
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if fields[0] != "Z" and int(fields[3]) in sessions:  # state, ..., session
                found.append(int(d.name))
        return found


def untwine(args: list[str], log: Path) -> dict[str, float]:
    """Run the real ``untwine`` command; wall time and the CPU time of it and its children
    (the local backend's workers; Ray's workers are the cluster's, counted apart)."""
    before = os.times()
    t0 = time.perf_counter()
    with open(log, "w") as f:
        r = subprocess.run(
            [PY, "-m", "untwine.cli", *args], stdout=f, stderr=subprocess.STDOUT, env=DRIVER_ENV
        )
    wall = time.perf_counter() - t0
    after = os.times()
    if r.returncode != 0:
        raise SystemExit(f"untwine {' '.join(args)} failed ({r.returncode}): see {log}")
    cpu = (after.children_user + after.children_system) - (
        before.children_user + before.children_system
    )
    return {"wall_s": wall, "driver_cpu_s": cpu}


def compare_shards(a: Path, b: Path) -> list[str]:
    problems = []
    names_a = sorted(p.name for p in a.glob("*.npz"))
    names_b = sorted(p.name for p in b.glob("*.npz"))
    if names_a != names_b:
        return [f"shards differ: {names_a} vs {names_b}"]
    for name in names_a:
        with np.load(a / name) as x, np.load(b / name) as y:
            if sorted(x.files) != sorted(y.files):
                problems.append(f"{name}: arrays {sorted(x.files)} vs {sorted(y.files)}")
                continue
            for k in x.files:
                if k == "meta":
                    mx, my = json.loads(str(x[k])), json.loads(str(y[k]))
                    for field in ("counts", "attempts", "log", "valid", "error"):
                        if mx.get(field) != my.get(field):
                            problems.append(f"{name}: meta {field} differs")
                elif x[k].shape != y[k].shape or not np.array_equal(
                    x[k], y[k], equal_nan=x[k].dtype.kind == "f"
                ):
                    problems.append(f"{name}: {k} differs")
    return problems


def manifest_episodes(folder: Path) -> dict[str, dict[str, Any]]:
    doc = json.loads((folder / "manifest.json").read_text())
    return {e["key"]: e for e in doc["episodes"]}


TIMES = ("compute_s", "wall_s", "cpu_s", "settle_s", "timing")
MEASURED = ("compute_s", "decision_ms_median", "mpph")
"""Metrics from measured computing time (MPPH counts it, thesis 3.5.1): they differ
from run to run; the other metrics are computed from the simulation alone."""


def bench_fingerprint(path: Path) -> tuple[dict[str, list], list[dict]]:
    """Per episode its attempts (every field but the measured times), and the metric rows
    without the metrics of measured times (:data:`MEASURED`)."""
    doc = json.loads(path.read_text())
    per: dict[str, list] = {}
    for a in doc["attempts"]:
        per.setdefault(a["episode"], []).append({k: v for k, v in a.items() if k not in TIMES})
    rows = [{k: v for k, v in r.items() if k not in MEASURED} for r in doc["results"]]
    return per, rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", default="u_bolt,s_hook")
    ap.add_argument("--parts", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=1, help="collection episodes per shape")
    ap.add_argument("--bench-parts", type=int, default=6)
    ap.add_argument("--bench-episodes", type=int, default=2, help="bench episodes per shape")
    ap.add_argument("--cpus", type=int, default=1, help="CPUs of each Ray node")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs here")
    args = ap.parse_args(argv)
    work = args.out or Path(tempfile.mkdtemp(prefix="untwine-ray-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"cores: {os.cpu_count()}; runs and logs in {work}")
    collect = ["collect", "--shapes", args.shapes, "--parts", str(args.parts)]
    collect += ["--episodes", str(args.episodes)]
    bench = ["bench", "--task", "empty", "--policy", "fge", "--shapes", args.shapes]
    bench += ["--parts", str(args.bench_parts), "--episodes", str(args.bench_episodes)]
    problems: list[str] = []
    cluster = Cluster(args.cpus, work)
    try:
        print(f"cluster: head {cluster.address}, {cluster.nodes()} nodes x {args.cpus} CPU")
        nodes = subprocess.run(
            [PY, "-c", NODES_PROBE, cluster.address],
            capture_output=True,
            text=True,
            env=DRIVER_ENV,
            timeout=300,
        )
        print(nodes.stdout.strip() or nodes.stderr.strip().splitlines()[-1])
        runs: dict[str, dict[str, float]] = {}
        for name, extra in (
            ("local", ["--workers", "2"]),
            ("ray", ["--backend", "ray", "--ray-address", cluster.address]),
        ):
            t = untwine([*collect, "--out", str(work / f"collect-{name}"), *extra], work / "c.log")
            eps = manifest_episodes(work / f"collect-{name}")
            t["episode_cpu_s"] = sum(float(e.get("cpu_s") or 0) for e in eps.values())
            t["samples"] = sum(sum(e["counts"].values()) for e in eps.values())
            runs[f"collect {name}"] = t
            log = work / f"bench-{name}.json"
            t = untwine([*bench, "--json", str(log), *extra], work / "b.log")
            doc = json.loads(log.read_text())
            t["episode_cpu_s"] = sum(float(e.get("cpu_s") or 0) for e in doc["episodes"])
            t["samples"] = len(doc["attempts"])
            runs[f"bench {name}"] = t
        problems += compare_shards(work / "collect-local", work / "collect-ray")
        a = bench_fingerprint(work / "bench-local.json")
        b = bench_fingerprint(work / "bench-ray.json")
        if a[0] != b[0]:
            problems.append("bench: the attempts differ")
        if a[1] != b[1]:
            problems.append("bench: the metrics differ")
        for name, t in runs.items():
            unit = "samples" if name.startswith("collect") else "attempts"
            n = max(int(t["samples"]), 1)
            print(
                f"{name:14s}: {int(t['samples'])} {unit}, {t['wall_s']:.1f} s wall, "
                f"episodes' CPU {t['episode_cpu_s']:.1f} s ({t['episode_cpu_s'] / n:.2f} s per "
                f"{unit[:-1]}), driver+children CPU {t['driver_cpu_s']:.1f} s"
            )
        for name in ("local", "ray"):
            eps = manifest_episodes(work / f"collect-{name}")
            print(
                f"collect {name:5s} samples per episode: "
                + ", ".join(f"{k} {sum(e['counts'].values())}" for k, e in eps.items())
            )
        for name, (per, _) in (("local", a), ("ray", b)):
            print(
                f"bench {name:5s} attempts/successes per episode: "
                + ", ".join(
                    f"{k} {len(v)}/{sum(1 for x in v if x['n_transported'] == 1)}"
                    for k, v in sorted(per.items())
                )
            )
        for row in a[1]:
            shown = {k: v for k, v in row.items() if isinstance(v, int | float)}
            print(f"bench metrics {row.get('policy')} {row.get('shape')}: {shown}")
    finally:
        cluster.stop()
    if problems:
        print("DIFFERENT from the local backend:\n  " + "\n  ".join(problems))
        return 1
    print("identical: collection shards array for array, bench attempts and metrics")
    return 0


NODES_PROBE = """
import sys
import time
from dataclasses import dataclass, field
from untwine.runs import RunOptions, execute, worker_info

@dataclass
class Items:
    keys: list
    episodes: dict = field(default_factory=dict)
    @property
    def missing(self):
        return [k for k in self.keys if k not in self.episodes]

def probe(key):  # a second each, so that the tasks spread over the nodes
    time.sleep(1.0)
    return worker_info(key)

items = Items([str(i) for i in range(8)])
execute(items, probe, RunOptions(backend="ray", ray_address=sys.argv[1]))
nodes = {}
for r in items.episodes.values():
    nodes.setdefault(r.get("node") or r["host"], set()).add(r["pid"])
print(f"8 probe tasks ran on {len(nodes)} nodes: "
      + "; ".join(f"{n[:8]} ({len(p)} worker processes)" for n, p in nodes.items()))
print("workers import untwine from", sorted({r["package"] for r in items.episodes.values()}))
"""


if __name__ == "__main__":
    sys.exit(main())
