"""Running many episodes: one typed run configuration, worker processes or Ray, progress.

``untwine bench``, ``untwine demo`` and ``untwine collect`` share
:class:`RunOptions` (seed, workers, backend, progress display), its command
line options (:func:`add_run_arguments`) and :func:`execute`, which runs
every missing item of a plan in worker processes or as Ray tasks and hands
each result over as it arrives, so that the caller can write it to disk at
once. Results never depend on the backend or the worker count: each item
seeds its own cell and policy.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import logging
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from untwine.errors import UntwineError

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class RunOptions:
    """How a run is executed (never what it computes)."""

    seed: int = 0
    workers: int = 2
    backend: str = "local"
    ray_address: str | None = None
    progress: bool = True
    torch: bool = True
    """Whether worker processes import torch before their first episode (needed when any
    item runs a learned policy: :func:`preload_torch`); False saves each worker the import."""

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise UntwineError(f"--seed must be a non-negative integer, got {self.seed}")
        if self.workers < 1:
            raise UntwineError(f"--workers must be at least 1, got {self.workers}")
        if self.backend not in BACKENDS:
            raise UntwineError(f"unknown backend {self.backend!r}; known: {', '.join(BACKENDS)}")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RunOptions:
        """The options of a command line; a Ray address that does not answer fails here,
        before any work or progress display."""
        options = cls(
            seed=args.seed,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
        )
        if options.backend == "ray":
            _probe(options.ray_address)
        return options


def add_run_arguments(p: argparse.ArgumentParser, seed: bool = True) -> None:
    """``--seed`` (unless ``seed=False``), ``--workers``, ``--backend``, ``--ray-address``."""
    if seed:
        p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--backend", choices=BACKENDS, default="local")
    p.add_argument("--ray-address", default=None, help="a Ray cluster (default: start one)")


class Plan(Protocol):
    """What :func:`execute` runs: items with a ``key``, and the results kept so far."""

    episodes: dict[str, dict[str, Any]]

    @property
    def missing(self) -> Sequence[Any]: ...


NO_TORCH_ENV = "UNTWINE_WORKER_NO_TORCH"
"""Set in a worker process of a run whose items need no torch (``RunOptions.torch``)."""


def preload_torch() -> None:
    """Import torch and torchvision before any OpenGL context exists in this process.

    torchvision loads triton's LLVM, which segfaults once Mesa's software
    renderer (llvmpipe, behind MuJoCo's EGL rendering here) is loaded. Worker
    processes run many episodes, so the first one imports them up front
    whatever its policy, unless the run said that none of its items needs torch
    (a local worker of ``RunOptions(torch=False)``: about 9 s of CPU saved per worker).
    """
    if os.environ.get(NO_TORCH_ENV) == "1":
        return
    try:
        import torchvision.models  # noqa: F401
        import torchvision.transforms.v2  # noqa: F401
    except ImportError:  # a vision-only install has no learned policies
        pass


def execute(
    plan: Plan,
    fn: Callable[[Any], dict[str, Any]],
    options: RunOptions,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> None:
    """Run the plan's missing items with ``fn``; ``on_done`` sees each result as it arrives.

    ``fn`` runs one item and returns its JSON-ready result with the item's
    ``key``; it must be a module-level function so that worker processes can
    import it. KeyboardInterrupt propagates after the finished results were
    handed to ``on_done``; items in flight are abandoned.
    """
    todo = list(plan.missing)
    if not todo:
        return

    def finish(result: dict[str, Any]) -> None:
        plan.episodes[result["key"]] = result
        if on_done is not None:
            on_done(result)

    if options.backend == "ray":
        _execute_ray(todo, options.ray_address, finish, fn)
    elif options.workers <= 1:
        for item in todo:
            finish(fn(item))
    else:
        _execute_pool(todo, options.workers, finish, fn, options.torch)


WORKER_THREADS = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
"""One thread each for Mesa's software rasteriser (llvmpipe, behind the depth camera),
OpenMP and OpenBLAS in every worker process: each worker is given one core, and two
workers that each start a thread per core fight over the cores. A value already in the
environment wins."""


def limit_threads() -> None:
    """This process computes on one core (worker processes; see :data:`WORKER_THREADS`).
    Must run before the first render and before OpenMP starts its threads."""
    for name, value in WORKER_THREADS.items():
        os.environ.setdefault(name, value)
    import cv2

    cv2.setNumThreads(1)


def _worker_setup(parent: int, torch: bool = True) -> None:
    """Every worker process: one thread of computing (:func:`limit_threads`); Ctrl-C is the
    parent's to handle (a terminal sends SIGINT to the whole process group; the parent
    then ends the workers), and it dies with the parent. ``torch=False``: no item of the
    run needs torch, so :func:`preload_torch` does nothing here."""
    limit_threads()
    if not torch:
        os.environ[NO_TORCH_ENV] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    end_with_parent(parent)


def end_with_parent(parent: int) -> None:
    """In a worker process: end it the moment the process ``parent`` dies.

    A killed run (``kill -9``, a crash) must not leave workers behind that go
    on computing for nobody. Linux sends the worker SIGKILL when its parent
    ends (``PR_SET_PDEATHSIG``); elsewhere, and as a second line, a daemon
    thread checks the parent's id twice a second.
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="end-with-parent", daemon=True).start()


def _execute_pool(
    todo: list[Any],
    workers: int,
    finish: Callable[[dict[str, Any]], None],
    fn: Callable[[Any], dict[str, Any]],
    torch: bool = True,
) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no inherited OpenGL or thread state
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_worker_setup,
        initargs=(os.getpid(), torch),
    )
    pending: set[Future] = set()
    try:
        for item in todo:
            pending.add(pool.submit(fn, item))
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    result = f.result()
                except BrokenProcessPool:
                    _stop(pool)
                    raise UntwineError(
                        "a worker process crashed (killed, or a fault in native code); the "
                        "finished episodes are kept: run again with --resume"
                    ) from None
                finish(result)
    except KeyboardInterrupt:
        _stop(pool)
        raise
    pool.shutdown(wait=True)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what is queued and end the workers now (their episodes in flight are lost)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # gone after shutdown
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=5)


PACKAGE = Path(__file__).resolve().parent
"""The ``untwine`` package this process runs: Ray ships it to every worker (``py_modules``)."""


@functools.cache
def code_fingerprint() -> str:
    """A hash of every file of the running ``untwine`` package (code, part catalog, shipped
    weights; not ``__pycache__``): two processes with the same fingerprint compute the same
    results from the same items."""
    h = hashlib.sha256()
    for f in sorted(PACKAGE.rglob("*")):
        rel = f.relative_to(PACKAGE)
        if "__pycache__" in rel.parts or f.suffix == ".pyc" or not f.is_file():
            continue
        h.update(rel.as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def ray_runtime_env() -> dict[str, Any]:
    """The runtime environment of untwine's Ray jobs (``ray.init``).

    The driver's own ``untwine`` package travels to every node (``py_modules``), so the
    workers run the driver's code whatever is installed there (a node started without the
    driver's ``PYTHONPATH`` imports whatever ``untwine`` its Python finds: an editable
    install of another checkout gave different samples for the same episodes). Workers
    compute on one thread (:data:`WORKER_THREADS`) and render like the driver
    (``MUJOCO_GL``, EGL by default).
    """
    env = dict(WORKER_THREADS)
    env["MUJOCO_GL"] = os.environ.get("MUJOCO_GL") or "egl"
    return {"py_modules": [str(PACKAGE)], "env_vars": env}


_ray_worker_ready = False


def ray_task(fn: Callable[[Any], dict[str, Any]], item: Any, code: str, cwd: str) -> dict[str, Any]:
    """One item in a Ray worker: refuses to compute with other code than the driver's
    (``code``, :func:`code_fingerprint`), works in the driver's folder ``cwd`` where this
    node has it (relative ``--out``, ``--report`` and part files), one thread."""
    global _ray_worker_ready
    found = code_fingerprint()
    if found != code:
        return {
            CODE_MISMATCH: f"a Ray worker on {socket.gethostname()} runs untwine {found} "
            f"from {PACKAGE}, this run untwine {code}"
        }
    if not _ray_worker_ready:
        limit_threads()
        _ray_worker_ready = True
    if os.path.isdir(cwd):
        os.chdir(cwd)
    return fn(item)


CODE_MISMATCH = "code_mismatch"


def worker_info(key: str) -> dict[str, Any]:
    """Where an item runs: host, process, the ``untwine`` it imports and its fingerprint, the
    renderer and thread settings (an item function for :func:`execute`, for checks)."""
    names = ("MUJOCO_GL", *WORKER_THREADS)
    ray = sys.modules.get("ray")
    node = None
    if ray is not None and ray.is_initialized():
        node = ray.get_runtime_context().get_node_id()
    return {
        "node": node,
        "key": key,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "package": str(PACKAGE),
        "code": code_fingerprint(),
        "env": {n: os.environ.get(n) for n in names},
    }


def _execute_ray(
    todo: list[Any],
    address: str | None,
    finish: Callable[[dict[str, Any]], None],
    fn: Callable[[Any], dict[str, Any]],
) -> None:
    try:
        import ray
    except ImportError:
        raise UntwineError("the ray backend needs Ray: pip install 'untwine[ray]'") from None
    _probe(address)
    started = False
    if not ray.is_initialized():
        # the shipped package holds the network weights (>10 MiB): Ray warns of every
        # such file, and there is nothing the user should change
        packaging = logging.getLogger("ray._private.runtime_env.packaging")
        level = packaging.level
        packaging.setLevel(logging.ERROR)
        try:
            ray.init(
                address=address,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
                runtime_env=ray_runtime_env(),
            )
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise UntwineError(f"cannot reach the Ray cluster at {address}: {exc}") from None
        finally:
            packaging.setLevel(level)
        started = True
    refs: list[Any] = []
    try:
        # a Ray this process did not start has its own job environment: the thread limits
        # go with the tasks, and the code check below catches a worker with other code
        task_env = None if started else {"env_vars": ray_runtime_env()["env_vars"]}
        remote = ray.remote(num_cpus=1, runtime_env=task_env)(ray_task)
        code, cwd = code_fingerprint(), os.getcwd()
        refs = [remote.remote(fn, item, code, cwd) for item in todo]
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            for r in ready:
                try:
                    result = ray.get(r)
                except ray.exceptions.RayError as exc:
                    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
                    last = lines[-1] if lines else type(exc).__name__  # the error, not its trace
                    raise UntwineError(
                        f"a Ray task failed ({last}); the finished episodes are kept: "
                        "run again with --resume"
                    ) from None
                if CODE_MISMATCH in result:
                    raise UntwineError(
                        f"{result[CODE_MISMATCH]}: its results would differ from a local "
                        "run's (untwine ships its own code when it connects to Ray itself)"
                    )
                finish(result)
    except (KeyboardInterrupt, UntwineError):
        for r in refs:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _probe(address: str | None, timeout_s: float = 5.0) -> None:
    """A Ray head ``host:port`` answers within ``timeout_s`` (Ray itself retries for minutes).
    No address (start a local Ray), ``auto`` and ``ray://`` client addresses are Ray's to
    check."""
    if not address or address == "auto" or address.startswith("ray://"):
        return
    host, _, port = address.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise UntwineError(f"--ray-address wants HOST:PORT, got {address!r}") from None
    try:
        socket.create_connection((host or "127.0.0.1", number), timeout=timeout_s).close()
    except OSError as exc:
        raise UntwineError(
            f"cannot reach the Ray cluster at {address} within {timeout_s:g} s "
            f"({exc.strerror or exc})"
        ) from None
