"""
A pool of daemon worker threads returning futures (they never delay the process's exit).

A job's exception is kept in its future without the frames it was raised through: a future
that stays cached (a failed decomposition, a timed-out plan) would otherwise keep every local
of those frames alive (the postures of a plan, the arrays of a mesh). The frames of an
unexpected error (not a ``QuadgraspError``) are kept as text, a note of the exception.
``wait_result`` waits for a job's future under a request's deadline, cancel event and the
service's shutdown.
"""

import concurrent.futures
import queue
import threading
import time
import traceback

from quadgrasp_core.errors import PlanningTimeout, QuadgraspError
from quadgrasp_core.serving.requests import Outcome, RequestFailure

# Slice, in seconds, in which a waiting request checks whether the service is shutting down.
WAIT_SLICE = 0.05
# The same for a request that can be cancelled (``PlanRequest.cancel``): how soon it notices.
CANCEL_SLICE = 0.01


def detached(exc, worker=False):
    """
    Return ``exc`` without its traceback (the frames and their locals are freed).

    ``worker``: ``exc`` was raised by a job; unless it is a ``QuadgraspError`` (a documented
    outcome), its traceback is first added to it as a note, so that the caller's
    ``traceback.format_exc()`` still shows where it came from.
    """
    if worker and not isinstance(exc, QuadgraspError) and exc.__traceback__ is not None:
        exc.add_note('raised in the worker thread:\n'
                     + ''.join(traceback.format_tb(exc.__traceback__)).rstrip())
    return exc.with_traceback(None)


def fresh_copy(exc):
    """
    Return a new exception like ``exc`` (type, arguments, attributes, notes), never raised.

    Raising the exception object that a future holds adds the raising frames to its
    traceback, each time: a cached failed future re-raised by every request would keep the
    frames of all of them (and their requests) alive. Raise a fresh copy instead.
    """
    try:
        copy = type(exc).__new__(type(exc), *exc.args)
        copy.args = exc.args
        copy.__dict__.update(vars(exc))  # attributes such as RequestFailure.code, and notes
    except Exception:  # an exception type that cannot be copied so
        copy = RuntimeError(f'{type(exc).__name__}: {exc}')
    return copy


class WorkersBusy(Exception):
    """The pool's queue is full: ``queued`` jobs wait for ``count`` busy threads."""

    def __init__(self, queued, count):
        super().__init__(f'{queued} jobs wait for {count} busy threads')
        self.queued = queued
        self.count = count


class Workers:
    """
    A pool of daemon threads running submitted functions, returning futures.

    Daemon threads (unlike ``concurrent.futures.ThreadPoolExecutor``'s) do not delay the exit of
    the process after SIGINT while a long decomposition is still running. ``max_queued``
    (None: unbounded) bounds the jobs waiting for a thread: ``submit`` raises ``WorkersBusy``
    beyond it, unless ``force``. A job whose future was cancelled while it waited is skipped.
    """

    def __init__(self, count, name, max_queued=None):
        self.count = count
        self.max_queued = max_queued
        self._queue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._waiting = 0
        self._running = 0
        self._threads = [
            threading.Thread(target=self._run, name=f'{name}-{i}', daemon=True)
            for i in range(count)]
        for thread in self._threads:
            thread.start()

    @property
    def idle(self):
        """Return how many threads would start a job submitted now at once."""
        with self._lock:
            return max(0, self.count - self._running - self._waiting)

    @property
    def queued(self):
        """Return how many submitted jobs wait for a thread."""
        with self._lock:
            return self._waiting

    def submit(self, function, *args, force=False):
        """Return a future of ``function(*args)`` run on a worker thread (see the class)."""
        future = concurrent.futures.Future()
        with self._lock:
            waiting = self._waiting - max(0, self.count - self._running)
            if (not force and self.max_queued is not None
                    and waiting >= self.max_queued):
                raise WorkersBusy(max(waiting, 0), self.count)
            self._waiting += 1
        self._queue.put((future, function, args))
        return future

    def shutdown(self):
        """Stop the threads after their current and queued jobs (daemon: exit does not wait)."""
        for _ in self._threads:
            self._queue.put(None)

    def _run(self):
        while True:
            job = self._queue.get()
            if job is None:
                return
            future, function, args = job
            with self._lock:
                self._waiting -= 1
                self._running += 1
            try:
                if not future.set_running_or_notify_cancel():
                    continue
                try:
                    future.set_result(function(*args))
                except BaseException as exc:  # handed to the waiting caller
                    future.set_exception(detached(exc, worker=True))
            finally:
                with self._lock:
                    self._running -= 1
                # An idle thread keeps nothing of its last job (the object it planned on).
                job = future = function = args = None


def wait_result(future, deadline, what, closing, cancel=None):
    """
    Return a future's result, raising PlanningTimeout at the deadline or at shutdown.

    ``deadline``: ``time.monotonic()`` seconds; ``what``: the timeout message; ``closing``:
    the service's shutdown ``threading.Event`` (``RequestFailure`` INTERNAL_ERROR within
    ``WAIT_SLICE`` once set). ``cancel`` (the request's ``threading.Event`` or None): when set,
    give up within ``CANCEL_SLICE`` (``RequestFailure`` TIMED_OUT); the caller then cancels a
    plan job no other request waits for. The future's error is raised as a ``fresh_copy``.
    """
    slice_ = WAIT_SLICE if cancel is None else CANCEL_SLICE
    while True:
        remaining = deadline - time.monotonic()
        if cancel is not None and cancel.is_set():
            raise RequestFailure(Outcome.TIMED_OUT, 'cancelled by the caller: the work '
                                 'stopped (a decomposition in flight stays cached)')
        if remaining <= 0.0:
            raise PlanningTimeout(what)
        if closing.is_set():
            raise RequestFailure(Outcome.INTERNAL_ERROR,
                                 'the node is shutting down; call again after restart')
        done, _ = concurrent.futures.wait([future], timeout=min(remaining, slice_))
        if not done:
            continue
        if future.cancelled():
            raise PlanningTimeout(f'{what} (its job was cancelled)')
        error = future.exception()
        if error is not None:
            # A copy: raising the future's own exception would add this request's frames
            # to its traceback, kept as long as the (cached) future.
            raise fresh_copy(error)
        return future.result()
