"""Where a campaign's cases run: in this process, on a pool of local processes, or on a Ray cluster.

Each back end is a generator of ``(case, row)`` in the order the cases finish, every row
:func:`autopilot.campaign.case.run_case` of the case's configuration, so the rows are the same on every back
end (only ``wall_s`` differs). Closing the generator early (an interrupt, an error) stops what is still
running: the pool's processes are terminated, Ray's tasks cancelled, and a Ray session the back end started is
shut down. ``ray`` is imported only by :func:`ray_cases` (the ``cluster`` extra).
"""
from __future__ import annotations

import multiprocessing
import os
import signal
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Iterator

from autopilot.campaign.spec import Case

__all__ = ["serial_cases", "pool_cases", "ray_cases", "RayUnavailable", "default_workers", "backend_session",
           "ray_session"]


class RayUnavailable(RuntimeError):
    """``--ray`` was asked for and Ray is not installed, or its cluster cannot be reached."""


def default_workers() -> int:
    """All local cores (the CPUs this process may run on)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _run(config: dict) -> dict:
    from autopilot.campaign.case import run_case

    return run_case(config)


def serial_cases(cases: list[Case]) -> Iterator[tuple[Case, dict]]:
    """One case after the other in this process."""
    for c in cases:
        yield c, _run(c.config)


def _die_with(parent_pid: int) -> None:
    """End this worker when the campaign's process dies, even by SIGKILL (which leaves it no time to stop the
    pool): Linux's parent-death signal, else a thread that watches the parent's pid."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, signal.SIGTERM, 0, 0, 0) == 0:  # PR_SET_PDEATHSIG
            if os.getppid() != parent_pid:  # it died before the call
                os._exit(1)
            return
    except (OSError, AttributeError):
        pass
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="campaign-parent-watch", daemon=True).start()


def _worker_init(parent_pid: int) -> None:
    # A Ctrl-C reaches the whole process group: the parent stops the pool, the workers do not print tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with(parent_pid)


def _new_pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))


def pool_cases(cases: list[Case], workers: int, executor: ProcessPoolExecutor | None = None
               ) -> Iterator[tuple[Case, dict]]:
    """The cases on ``workers`` local processes (started by ``spawn``: nothing of this process is inherited but
    its environment; each imports the simulator once). A worker that dies raises ``BrokenProcessPool``; the
    workers end with the campaign's process, however it ends. ``executor``: a pool kept for many campaigns
    (:func:`backend_session`), left running when the cases finish (stopped, as ours, when they do not)."""
    ex = executor if executor is not None else _new_pool(workers)
    finished = False
    try:
        pending = {ex.submit(_run, c.config): c for c in cases}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: pending[f].index):
                c = pending.pop(f)
                yield c, f.result()
        finished = True
    finally:
        if finished:
            if executor is None:
                ex.shutdown(wait=True)
        else:
            ex.shutdown(wait=False, cancel_futures=True)
            terminate = getattr(ex, "terminate_workers", None)  # Python >= 3.14
            if terminate is not None:
                terminate()
            else:
                for p in list((getattr(ex, "_processes", None) or {}).values()):
                    p.terminate()
                for p in list((getattr(ex, "_processes", None) or {}).values()):
                    p.join(5)


def _ray_init(ray, address: str, workers: int | None) -> bool:
    """Start or join a Ray session; True when this call started it (then it is ours to shut down)."""
    if ray.is_initialized():
        return False  # a session this process already has (e.g. a test's) is used as it is
    try:
        if address == "local":
            ray.init(num_cpus=workers or default_workers(), include_dashboard=False,
                     _node_ip_address="127.0.0.1", log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        what = "start a local Ray" if address == "local" else f"join the Ray cluster at {address!r}"
        raise RayUnavailable(f"cannot {what}: {exc}") from None
    return True


def ray_cases(cases: list[Case], address: str, workers: int | None) -> Iterator[tuple[Case, dict]]:
    """The cases as Ray tasks (one CPU each).

    Parameters
    ----------
    address : ``local`` (start a Ray on this machine, loopback only: ``127.0.0.1``, no dashboard, ``workers``
        CPUs or all), ``auto`` (join the cluster this machine belongs to) or a cluster's address.
    workers : the local Ray's CPUs (None: all); ignored when joining a cluster.
    """
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--ray needs Ray: pip install 'nnauv-autopilot[cluster]'") from None
    started = _ray_init(ray, address, workers)
    task = ray.remote(num_cpus=1)(_run)
    pending: dict = {}
    try:
        pending = {task.remote(c.config): c for c in cases}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                c = pending.pop(ref)
                yield c, ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


class Session:
    """What many campaigns in a row share (:func:`backend_session`): a local process pool (its workers import the
    simulator and load the compiled kernels once, not once per campaign: a few seconds each) or a Ray session."""

    def __init__(self, pool: ProcessPoolExecutor | None = None, pool_workers: int = 0):
        self.pool = pool
        self.pool_workers = pool_workers


@contextmanager
def ray_session(address: str | None, workers: int | None) -> Iterator[None]:
    """One Ray session for many campaigns (each would otherwise start its own): ``local`` starts one on this
    machine, loopback only (no dashboard), ``auto`` or an address joins a cluster; None: no Ray. Shut down at
    the end if this call started it."""
    if address is None:
        yield
        return
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--ray needs Ray (the 'cluster' extra): pip install -e '.[cluster]'") from None
    started = _ray_init(ray, address, workers)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


@contextmanager
def backend_session(workers: int | None, ray: str | None = None) -> Iterator[Session]:
    """The back end kept for many :func:`autopilot.campaign.run.run_campaign` calls (a tune's trials): with
    ``ray``, one Ray session; else, for more than one worker, one local process pool, ended at the exit."""
    if ray is not None:
        with ray_session(ray, workers):
            yield Session()
        return
    n = workers or default_workers()
    if n <= 1:
        yield Session()
        return
    ex = _new_pool(n)
    try:
        yield Session(ex, n)
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
