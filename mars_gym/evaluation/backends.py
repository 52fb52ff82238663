"""Where a sweep's runs execute: a local process pool (the default) or Ray tasks.

Both take the same tasks and hand every finished row to ``on_row`` as it comes, so runs.csv,
resume and the progress bar are the same whichever runs them. A run that raises comes back as a
row with its error (``sweep.run_task``); only a worker that dies outright ends the sweep.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context

from mars_gym.world import World

from .sweep import RunTask, run_task

__all__ = ["BACKENDS", "run_here", "run_pool", "run_ray"]

BACKENDS = ("pool", "ray")


def run_here(tasks: list[RunTask], on_row: Callable[[RunTask, dict], None]) -> None:
    """Run ``tasks`` one after another in this process (``--jobs 0``: for a debugger or profiler)."""
    for t in tasks:
        on_row(t, run_task(t))
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _worker_init() -> None:
    """In each pool worker: leave Ctrl-C to the sweep (which stops the pool itself), and die with
    the sweep's process, even when it is killed with SIGKILL and cannot clean up."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() == 1:  # the parent died before prctl took hold
            os._exit(1)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    # the runs in flight end now, not when they are done; shutdown() forgets the workers, so they
    # are taken first (the executor has no public handle on them before Python 3.14)
    workers = list((getattr(pool, "_processes", None) or {}).values())
    for proc in workers:
        proc.terminate()
    pool.shutdown(wait=True, cancel_futures=True)
    for proc in workers:
        proc.join(timeout=5)


def run_pool(tasks: list[RunTask], jobs: int, on_row: Callable[[RunTask, dict], None]) -> None:
    """Run ``tasks`` on ``jobs`` worker processes, longest first as given."""
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=_worker_init)
    try:
        pending = {pool.submit(run_task, t): t for t in tasks}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_row(pending.pop(fut), fut.result())
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


#: seconds to wait for a Ray cluster's address to answer before the sweep is refused
RAY_CONNECT_TIMEOUT_S = 5.0


def check_ray(address: str | None) -> None:
    """Fail now, in one line, when ``--backend ray`` cannot run: Ray missing, or no cluster
    answering at ``address`` (a host:port or ray://host:port is probed over TCP for
    ``RAY_CONNECT_TIMEOUT_S``; Ray itself would retry for minutes). ``auto`` is looked up as
    Ray does, from the cluster started on this node."""
    try:
        import ray  # noqa: F401
    except ImportError as exc:
        raise RuntimeError("--backend ray needs Ray: pip install 'mars_gym[ray]'") from exc
    if address is None:
        return  # a local Ray of --jobs CPUs is started
    if address == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address_or_die

            canonicalize_bootstrap_address_or_die("auto")
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise RuntimeError(f"--address auto: cannot reach a Ray cluster at 'auto': no cluster runs on this "
                               f"node ({str(exc).splitlines()[0]}); start one with `ray start --head`, or give "
                               "--address HOST:PORT") from exc
        except ImportError:
            pass  # another Ray version: ray.init says it
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise RuntimeError(f"--address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise RuntimeError(f"--address {address!r}: cannot reach a Ray cluster at {hostport} "
                           f"({exc.strerror or exc}, within {RAY_CONNECT_TIMEOUT_S:g} s)") from exc


def run_ray(tasks: list[RunTask], worlds: dict[str, World], on_row: Callable[[RunTask, dict], None],
            address: str | None = None, jobs: int | None = None) -> None:
    """Run ``tasks`` as Ray tasks: on the cluster at ``address``, or on a local Ray of ``jobs`` CPUs.

    Each map goes to the object store once (no shared file system needed); every node needs
    mars_gym installed, the same version as here."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("--backend ray needs Ray: pip install 'mars_gym[ray]'") from exc
    started = not ray.is_initialized()
    if started:
        kwargs = {"address": address} if address else {"num_cpus": jobs}
        try:
            ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
        except ConnectionError as exc:
            raise RuntimeError(f"--address {address!r}: cannot reach a Ray cluster at {address} "
                               f"({str(exc).splitlines()[0]})") from exc
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
        refs = {digest: ray.put(world) for digest, world in worlds.items()}
        pending = {remote.remote(t, refs[t.map_digest]): t for t in tasks}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    on_row(pending.pop(ref), ray.get(ref))
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()
