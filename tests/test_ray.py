"""Running episodes elsewhere (issue 17): Ray workers run the driver's own code on one
thread and collect the samples a local run collects, array for array; numpy computes on
one thread."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from untwine import runs
from untwine.cli import main
from untwine.errors import UntwineError
from untwine.learn.samples import shard_files
from untwine.runs import CODE_MISMATCH, PACKAGE, RunOptions, code_fingerprint, execute

ARGS = ["--shapes", "u_bolt", "--parts", "3", "--max-attempts", "3", "--size", "64"]


@dataclass
class Items:
    keys: list[str]
    episodes: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def missing(self) -> list[str]:
        return [k for k in self.keys if k not in self.episodes]


def test_code_fingerprint_sees_every_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "data").mkdir(parents=True)
    (pkg / "__pycache__").mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "data" / "w.bin").write_bytes(b"\0\1")
    monkeypatch.setattr(runs, "PACKAGE", pkg)
    prints = []
    for change in (
        lambda: None,
        lambda: (pkg / "__pycache__" / "a.pyc").write_bytes(b"junk"),  # not code: same
        lambda: (pkg / "a.py").write_text("x = 2\n"),
        lambda: (pkg / "data" / "w.bin").write_bytes(b"\0\2"),
        lambda: (pkg / "b.py").write_text(""),
    ):
        change()
        runs.code_fingerprint.cache_clear()
        prints.append(runs.code_fingerprint())
    runs.code_fingerprint.cache_clear()
    assert prints[0] == prints[1]
    assert len(set(prints[1:])) == 4


def test_a_worker_with_other_code_computes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path.parent)
    calls: list[str] = []

    def fn(key: str) -> dict[str, Any]:
        calls.append(key)
        return {"key": key, "cwd": str(Path.cwd())}

    refused = runs.ray_task(fn, "a", "0" * 16, str(tmp_path))
    assert CODE_MISMATCH in refused and calls == []
    done = runs.ray_task(fn, "a", code_fingerprint(), str(tmp_path))
    assert done == {"key": "a", "cwd": str(tmp_path)}  # in the driver's folder


def test_untwine_connects_with_its_code_and_thread_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray connection exists")
    seen: dict[str, Any] = {}

    def init(**kwargs: Any) -> None:
        seen.update(kwargs)
        raise ConnectionError("no cluster in this test")

    monkeypatch.setattr(ray, "init", init)
    with pytest.raises(UntwineError, match="cannot reach"):
        execute(Items(["a"]), runs.worker_info, RunOptions(backend="ray"))
    env = seen["runtime_env"]
    assert env["py_modules"] == [str(PACKAGE)]
    assert env["env_vars"]["LP_NUM_THREADS"] == "1" and env["env_vars"]["MUJOCO_GL"]


@pytest.fixture(scope="module")
def ray_session() -> Any:
    """One Ray for the tests below, started as :func:`untwine.runs.execute` starts one."""
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray connection exists")
    ray.init(
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        runtime_env=runs.ray_runtime_env(),
    )
    yield ray
    ray.shutdown()


def test_ray_workers_run_the_drivers_code(
    ray_session: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    items = Items(["a", "b"])
    execute(items, runs.worker_info, RunOptions(backend="ray"))
    for r in items.episodes.values():
        assert r["code"] == code_fingerprint()
        # the copy Ray shipped, not the untwine the node's Python would import
        assert Path(r["package"]).resolve() != PACKAGE
        assert r["env"]["LP_NUM_THREADS"] == "1" and r["env"]["MUJOCO_GL"]
    with pytest.raises(UntwineError, match="invalid literal"):  # a task that raises: one line
        execute(Items(["not a number"]), int, RunOptions(backend="ray"))
    monkeypatch.setattr(runs, "code_fingerprint", lambda: "another-version")
    with pytest.raises(UntwineError, match="runs untwine"):
        execute(Items(["c"]), runs.worker_info, RunOptions(backend="ray"))


def test_ray_collects_the_local_samples(
    ray_session: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["collect", *ARGS, "--out", "local", "--workers", "1"]) == 0
    assert main(["collect", *ARGS, "--out", "ray", "--backend", "ray"]) == 0  # relative --out
    local, ray = shard_files(tmp_path / "local"), shard_files(tmp_path / "ray")
    assert [p.name for p in local] == [p.name for p in ray] and local
    n = 0
    for a_path, b_path in zip(local, ray, strict=True):
        with np.load(a_path) as a, np.load(b_path) as b:
            assert sorted(a.files) == sorted(b.files)
            for k in a.files:
                if k != "meta":  # meta holds timings
                    np.testing.assert_array_equal(a[k], b[k], err_msg=f"{a_path.name}: {k}")
                    n += a[k].size
    assert n > 0


def test_untwine_computes_numpy_products_on_one_thread() -> None:
    """numpy's OpenBLAS threads spin between the small products untwine makes (issue 17:
    DepthFrame.to_world took a third of a one-worker collection's CPU)."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    code = "import untwine, os; print(os.environ.get('OPENBLAS_NUM_THREADS'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "1", out.stderr
    env["OPENBLAS_NUM_THREADS"] = "3"  # the user's choice wins
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "3", out.stderr
