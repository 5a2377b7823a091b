"""How many threads silenv's compiled code may use, and the pool that shares a batch out between them.

- :func:`available_cores`: the cores this process may run on (``os.sched_getaffinity``, so a process
  pinned by ``taskset``, a container's CPU set or a job scheduler sees its own share, not the machine's).
- :func:`default_threads`: what a renderer uses when no ``threads`` setting is given: the environment
  variable ``SILENV_THREADS`` when set (a sweep's workers get their share this way), else every
  available core.
- :func:`share_cores`: threads per worker when ``workers`` processes run side by side (sweeps, vector
  envs, training), so that workers x threads never exceeds the cores.
- :class:`ThreadPool`: helper threads that pull chunks of a batch from a shared counter. They block on
  a condition while idle (they never spin, so they cost nothing beside other work), and chunks are
  handed out as threads come free, so a thread the operating system has descheduled to serve another
  process delays only the chunk it holds, not a whole static share of the batch.
"""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Callable

from silenv.core.checks import is_whole
from silenv.core.exceptions import OptionError

__all__ = ["available_cores", "default_threads", "check_threads", "share_cores", "ThreadPool", "THREADS_ENV"]

THREADS_ENV = "SILENV_THREADS"


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def check_threads(value: object, what: str = "threads") -> int | None:
    """``value`` as a thread count from 1 to the available cores, or None (the default); OptionError naming
    ``what`` otherwise."""
    if value is None:
        return None
    cores = available_cores()
    if not is_whole(value):
        raise OptionError(f"{what} must be a whole number of threads from 1 to {cores}, or null for all of this "
                          f"process's cores, got {value!r}")
    count = int(value)
    if not 1 <= count <= cores:
        raise OptionError(f"{what} must be from 1 to {cores} (the cores this process may use, "
                          f"os.sched_getaffinity), got {count}: more threads than cores only compete for them")
    return count


def default_threads() -> int:
    """Threads a renderer uses when not told: ``SILENV_THREADS`` if set, else :func:`available_cores`."""
    text = os.environ.get(THREADS_ENV, "").strip()
    if not text:
        return available_cores()
    try:
        value = int(text)
    except ValueError:
        raise OptionError(f"{THREADS_ENV} must be a whole number of threads, got {text!r}") from None
    return min(check_threads(value, THREADS_ENV) or 1, available_cores())


def share_cores(workers: int, threads: int | None = None, what: str = "workers") -> int:
    """Threads per worker for ``workers`` processes side by side: ``threads`` if given and workers x threads
    fits the cores (OptionError otherwise), else the cores divided between the workers (at least 1)."""
    cores = available_cores()
    given = check_threads(threads)
    if given is None:
        return max(1, cores // max(1, workers))
    if given * workers > cores:
        raise OptionError(f"{workers} {what} x {given} threads each is {given * workers} threads for the {cores} "
                          f"cores this process may use: give fewer threads (at most {max(1, cores // workers)} "
                          f"with {workers} {what}) or fewer {what}")
    return given


class _Job:
    """One batch shared out: ``work(first, last)`` over ``n`` units in chunks of ``chunk``."""

    def __init__(self, work: Callable[[int, int], None], n: int, chunk: int):
        self.work, self.n, self.chunk = work, n, chunk
        self.chunks = -(-n // chunk)
        self._next = itertools.count()  # next() on it is atomic under the GIL
        self._done = 0
        self._cond = threading.Condition()
        self.error: BaseException | None = None

    def run(self) -> None:
        """Draw chunks until none is left; each chunk is counted done even if it failed."""
        while True:
            k = next(self._next)
            if k >= self.chunks:
                return
            try:
                if self.error is None:
                    self.work(k * self.chunk, min(self.n, (k + 1) * self.chunk))
            except BaseException as exc:  # re-raised in the calling thread
                self.error = exc
            with self._cond:
                self._done += 1
                if self._done == self.chunks:
                    self._cond.notify_all()

    def wait(self) -> None:
        with self._cond:
            self._cond.wait_for(lambda: self._done == self.chunks)


class ThreadPool:
    """Helper threads for :meth:`run`; made lazily, daemons, and made again in a forked child (threads are
    not inherited by ``fork``). One pool serves every renderer of a process: calls from several Python
    threads at once share its helpers."""

    def __init__(self) -> None:
        self._reset()

    def _reset(self) -> None:
        self._pid = os.getpid()
        self._cond = threading.Condition(threading.Lock())
        self._queue: list[_Job] = []
        self._helpers: list[threading.Thread] = []

    @property
    def helpers(self) -> int:
        """Helper threads started in this process so far."""
        return len(self._helpers) if self._pid == os.getpid() else 0

    def _ensure(self, count: int) -> None:
        while len(self._helpers) < count:
            thread = threading.Thread(target=self._serve, name=f"silenv-render-{len(self._helpers) + 1}", daemon=True)
            self._helpers.append(thread)
            thread.start()

    def _serve(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: bool(self._queue))
                job = self._queue.pop(0)
            job.run()

    def run(self, work: Callable[[int, int], None], n: int, threads: int, chunk: int) -> None:
        """Call ``work(first, last)`` over ``range(n)`` in chunks of ``chunk``, on this thread and up to
        ``threads - 1`` helpers; returns when every chunk is done and re-raises the first error.

        ``work`` must release the GIL (a ``nogil`` compiled function) for the threads to run at once.
        """
        job = _Job(work, n, max(1, chunk))
        helpers = min(threads, job.chunks) - 1
        if self._pid != os.getpid():  # a forked child: its parent's helpers (and locks) are not its own
            self._reset()
        if helpers > 0:
            with self._cond:
                self._ensure(helpers)
                self._queue.extend([job] * helpers)
                self._cond.notify(helpers)
        job.run()
        job.wait()
        if job.error is not None:
            raise job.error
