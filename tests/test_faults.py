"""Faults: a two-worker `collect` or `bench` killed (SIGTERM, SIGKILL) leaves no process
behind and resumes to the results of an uninterrupted run; damaged shards are redone on
resume; a lost manifest is rebuilt from the shards.

Small on purpose: 3 parts, 2 attempts, 4 episodes (collect) or 3 (bench).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from untwine.collect.dataset import check_dataset, read_meta
from untwine.learn.samples import MANIFEST, shard_files

SRC = Path(__file__).resolve().parents[1] / "src"
# Enough episodes that a run is still working when the first one is written and the
# signal goes out (with 4 tiny episodes, two free cores finished them all first).
N_COLLECT, N_BENCH = 10, 6
COLLECT = ["collect", "--shapes", "u_bolt", "--parts", "3", "--max-attempts", "2"]
COLLECT += ["--size", "64", "--episodes", str(N_COLLECT), "--workers", "2"]
BENCH = ["bench", "--task", "empty", "--policy", "fge", "--shapes", "u_bolt", "--parts", "3"]
BENCH += ["--attempts", "2", "--episodes", str(N_BENCH), "--workers", "2"]


def _as_in_a_terminal() -> None:
    """Ctrl-C at its default, as a terminal's foreground job has it: a test suite started in
    the background of a non-interactive shell (``make test &``) ignores SIGINT, and the
    run would inherit that and never see the test's Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def untwine(*argv: str, **kw: object) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.Popen(
        [sys.executable, "-m", "untwine.cli", *argv],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as in a terminal
        preexec_fn=_as_in_a_terminal,
        **kw,  # type: ignore[arg-type]
    )


def finish(*argv: str) -> None:
    proc = untwine(*argv)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err


def _stat(pid: int) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()  # state, ppid, ...


def descendants(pid: int) -> set[int]:
    """Every living process under ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit() and (st := _stat(int(p.name))) is not None and st[0] != "Z":
            parents[int(p.name)] = int(st[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def interrupt(proc: subprocess.Popen, ready: object, sig: signal.Signals) -> str:
    """Wait until ``ready()``, send ``sig`` to the run's parent; every process of the run
    must be gone 5 s later. Returns the run's stderr."""
    t0 = time.time()
    while not ready():
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.time() - t0 < 240, "the run made no progress"
        time.sleep(0.05)
    workers = descendants(proc.pid)
    assert len(workers) >= 2, workers  # the two workers (and multiprocessing's helpers)
    if sig == signal.SIGINT:  # Ctrl-C in a terminal: the whole process group
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    proc.wait(timeout=60)
    deadline = time.time() + 5.0
    while any(alive(p) for p in workers) and time.time() < deadline:
        time.sleep(0.1)
    left = [p for p in workers if alive(p)]
    for p in left:  # do not leave them to the next test (they hold the stderr pipe too)
        os.kill(p, signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    assert not left, f"processes of the killed run still alive after 5 s: {left}"
    if sig != signal.SIGKILL:  # finished work kept, the way on printed, no traceback
        assert proc.returncode == 130, err
        assert "--resume" in err and "Traceback" not in err, err
    return err


# ------------------------------------------------------------------ collect
def episodes_of(out: Path) -> dict[str, tuple]:
    """Per episode: counts, attempts, validity and the attempt log from its shard."""
    doc = json.loads((out / MANIFEST).read_text())
    assert doc["complete"], doc
    rows = {}
    for e in doc["episodes"]:
        meta = read_meta(out / e["shard"])
        rows[e["key"]] = (e["counts"], e["attempts"], e["valid"], json.dumps(meta["log"]))
    return rows


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    out = tmp_path_factory.mktemp("reference") / "ds"
    finish(*COLLECT, "--out", str(out))
    rows = episodes_of(out)
    assert len(rows) == N_COLLECT
    return rows


@pytest.mark.parametrize(
    "sig", [signal.SIGTERM, signal.SIGKILL, signal.SIGINT], ids=["term", "kill", "ctrl-c"]
)
def test_killed_collection_leaves_no_worker_and_resumes_to_the_same_data(
    tmp_path: Path, collected: dict, sig: signal.Signals
) -> None:
    out = tmp_path / "ds"
    proc = untwine(*COLLECT, "--out", str(out))
    interrupt(proc, lambda: bool(shard_files(out)), sig)
    kept = {p.name: p.stat().st_mtime_ns for p in shard_files(out)}
    assert 0 < len(kept) < N_COLLECT, kept
    time.sleep(0.5)  # a worker that outlived its parent would write now: none may
    assert {p.name for p in shard_files(out)} == set(kept)
    finish("collect", "--out", str(out), "--resume", "--workers", "2")
    assert episodes_of(out) == collected
    for name, stamp in kept.items():  # finished episodes were not redone
        assert (out / name).stat().st_mtime_ns == stamp
    assert not list(out.glob(".*.tmp-*"))
    rep = check_dataset(out)
    assert rep.ok and rep.shards == N_COLLECT, rep.problems


def test_damaged_shards_are_redone_and_a_lost_manifest_rebuilt(
    tmp_path: Path, collected: dict
) -> None:
    out = tmp_path / "ds"
    finish(*COLLECT, "--out", str(out))
    a, b, c = shard_files(out)[:3]
    data = a.read_bytes()
    a.write_bytes(data[: len(data) // 2])  # truncated
    data = bytearray(b.read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 64):  # flipped bytes
        data[i] ^= 0xFF
    b.write_bytes(bytes(data))
    stamp = c.stat().st_mtime_ns
    (out / MANIFEST).write_text((out / MANIFEST).read_text()[:100])  # truncated too
    # a new collection refuses the folder; resume without the first run's settings too
    proc = untwine(*COLLECT[:-2], "--workers", "1", "--out", str(out))
    assert proc.wait(timeout=120) == 2
    proc = untwine("collect", "--out", str(out), "--resume", "--workers", "1")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "first run's settings" in err, err
    assert len(shard_files(out)) == N_COLLECT and not list(out.glob("*.damaged-*"))  # untouched
    finish(*COLLECT, "--out", str(out), "--resume")
    assert episodes_of(out) == collected
    assert c.stat().st_mtime_ns == stamp  # a valid shard is never rewritten
    assert len(list(out.glob("*.damaged-*"))) == 2  # kept aside, not deleted
    rep = check_dataset(out)
    assert rep.ok and rep.shards == N_COLLECT, rep.problems
    # the repaired dataset draws: into a folder, or under exactly the name given
    (tmp_path / "pics").mkdir()
    finish("data", "show", str(out), "--out", str(tmp_path / "pics"))
    finish("data", "show", str(out), "--out", str(tmp_path / "noext"))
    assert (tmp_path / "pics" / "sample-0.png").stat().st_size > 1000
    assert (tmp_path / "noext").read_bytes()[:4] == b"\x89PNG"


# ------------------------------------------------------------------ bench
def bench_episodes(log: Path) -> dict[str, tuple]:
    doc = json.loads(log.read_text())
    assert doc["complete"], doc["config"]
    drop = ("compute_s",)
    attempts: dict[str, list] = {}
    for a in doc["attempts"]:
        attempts.setdefault(a["episode"], []).append({k: v for k, v in a.items() if k not in drop})
    return {
        e["key"]: (e["valid"], e["parts_at_start"], json.dumps(attempts.get(e["key"], [])))
        for e in doc["episodes"]
    }


@pytest.fixture(scope="module")
def benched(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    log = tmp_path_factory.mktemp("bench") / "log.json"
    finish(*BENCH, "--json", str(log))
    rows = bench_episodes(log)
    assert len(rows) == N_BENCH
    return rows


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["term", "kill"])
def test_killed_benchmark_leaves_no_worker_and_resumes_to_the_same_results(
    tmp_path: Path, benched: dict, sig: signal.Signals
) -> None:
    log = tmp_path / "log.json"

    def one_done() -> bool:
        try:
            return len(json.loads(log.read_text())["episodes"]) >= 1
        except (OSError, ValueError, KeyError):
            return False

    proc = untwine(*BENCH, "--json", str(log))
    interrupt(proc, one_done, sig)
    kept = json.loads(log.read_text())
    assert not kept["complete"]
    finish("bench", "--resume", str(log), "--workers", "2")
    assert bench_episodes(log) == benched
    if sig == signal.SIGKILL:  # once: resuming a complete log shows it, rewrites nothing
        text, stamp = log.read_text(), log.stat().st_mtime_ns
        finish("bench", "--resume", str(log))
        assert log.read_text() == text and log.stat().st_mtime_ns == stamp
