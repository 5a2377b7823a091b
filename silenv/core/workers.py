"""Worker processes that stop when told and never outlive the process that started them.

- :func:`become_worker`: what a worker does first: it ignores SIGINT (a terminal's Ctrl-C reaches the
  whole process group, and the parent decides what stops: no worker prints a traceback) and exits as
  soon as its parent dies (Linux's ``PR_SET_PDEATHSIG``, and a thread that checks the parent's pid every
  0.2 s where that is not available), so a parent killed with SIGKILL leaves no worker behind.
- :class:`WorkerPool`: ``workers`` spawned processes (fresh interpreters: no EGL or thread state
  inherited) that each hold one task at a time: a task is handed out only when a worker is free, so a stop
  never leaves a queue of tasks that would still start. :meth:`WorkerPool.stop` collects the results
  already sent, then terminates every worker (killing those that do not end within ``grace`` seconds)
  and returns the results collected.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from silenv.core.exceptions import WorkerError

__all__ = ["become_worker", "WorkerPool"]

_PR_SET_PDEATHSIG = 1
_POLL_S = 0.2


def _exit_with_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)  # the parent is gone: nothing of this process is wanted any more
        time.sleep(_POLL_S)


def become_worker(parent: int | None = None) -> None:
    """Make this process a worker of ``parent`` (default: its parent now); see the module docstring."""
    parent = os.getppid() if parent is None else parent
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass  # the polling thread below still ends this process
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)
    threading.Thread(target=_exit_with_parent, args=(parent,), name="silenv-watch-parent", daemon=True).start()


def _serve(fn: Callable[[Any], Any], initializer: Callable[..., None] | None, initargs: Sequence[Any],
           conn: Connection, parent: int) -> None:
    become_worker(parent)
    if initializer is not None:
        initializer(*initargs)
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):  # the parent closed its end: nothing more to do
            return
        if item is None:
            return
        index, payload = item
        try:
            conn.send((index, True, fn(payload)))
        except BaseException as exc:  # noqa: BLE001  reported to the parent, which decides
            conn.send((index, False, f"{type(exc).__name__}: {exc}"))


class WorkerPool:
    """Run ``fn`` (a module-level function) over tasks in ``workers`` spawned processes; see the module
    docstring. Each worker talks to the pool over a pipe of its own (no shared queue, so no lock or
    semaphore can be left held by a worker that was ended). Use it as a context manager, or call
    :meth:`stop`."""

    def __init__(self, fn: Callable[[Any], Any], workers: int, initializer: Callable[..., None] | None = None,
                 initargs: Sequence[Any] = (), grace: float = 2.0):
        ctx = multiprocessing.get_context("spawn")
        self._conns: list[Connection] = []
        self._procs = []
        for k in range(workers):
            ours, theirs = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(fn, initializer, tuple(initargs), theirs, os.getpid()),
                               daemon=True, name=f"silenv-worker-{k}")
            proc.start()
            theirs.close()  # the worker holds its end: ours sees EOF when it dies
            self._conns.append(ours)
            self._procs.append(proc)
        self._grace = grace
        self._held: dict[int, int] = {}  # worker -> index of the task it holds
        self._stopped = False

    @property
    def pids(self) -> list[int]:
        """The workers' process ids (for tests that check none is left)."""
        return [p.pid for p in self._procs if p.pid is not None]

    def map_unordered(self, tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, fn(tasks[index]))`` for every task, in the order they finish. A task whose ``fn`` raised
        yields the exception as :class:`WorkerError`; a worker that died raises it."""
        todo = list(range(len(tasks)))[::-1]
        free = list(range(len(self._procs)))[::-1]
        done = 0
        while done < len(tasks):
            while free and todo:
                worker, index = free.pop(), todo.pop()
                self._held[worker] = index
                self._conns[worker].send((index, tasks[index]))
            for worker, (index, ok, value) in self._next_results():
                del self._held[worker]
                free.append(worker)
                done += 1
                yield index, value if ok else WorkerError(value)

    def _next_results(self) -> list[tuple[int, tuple[int, bool, Any]]]:
        busy = {self._conns[w]: w for w in self._held}
        while True:
            ready = wait(list(busy), timeout=_POLL_S)
            out = []
            for conn in ready:
                assert isinstance(conn, Connection)
                try:
                    out.append((busy[conn], conn.recv()))
                except (EOFError, OSError):
                    raise WorkerError("a worker process died (killed, or out of memory: try fewer workers); the "
                                      "finished runs are kept, run again to go on") from None
            if out:
                return out

    def stop(self) -> list[tuple[int, Any]]:
        """Collect the results already sent, then end every worker; returns those results. Idempotent."""
        collected: list[tuple[int, Any]] = []
        if self._stopped:
            return collected
        self._stopped = True
        for worker in list(self._held):  # before any worker is ended: what was finished is kept
            conn = self._conns[worker]
            try:
                while conn.poll(0):
                    index, ok, value = conn.recv()
                    collected.append((index, value if ok else WorkerError(value)))
            except (EOFError, OSError):
                pass
        for proc in self._procs:
            if proc.is_alive():
                proc.terminate()
        deadline = time.monotonic() + self._grace
        for proc in self._procs:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in self._conns:
            conn.close()
        return collected

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
