"""
Exception types raised by quadgrasp_core.

Every error that bad input can cause is one of these, with a message that says what was wrong
and what to change. They subclass ``ValueError`` where the cause is a bad value, so callers that
only know the standard library can still catch them.

Deadlines (``Deadline``, ``check_deadline``, ``deadline_scope``): a time budget that long loops
(ray casting, clustering, contact) check cooperatively between batches and raise
``PlanningTimeout`` from. ``in_batches`` runs vectorised work in batches sized by the rate
measured so far, so that one batch takes about ``BATCH_SECONDS`` whatever an item costs.
"""

import contextlib
import math
import threading
import time


class QuadgraspError(Exception):
    """Base class of every error raised on purpose by quadgrasp_core."""


class MeshError(QuadgraspError, ValueError):
    """The mesh is unusable: empty, non-finite, indices out of range, or too degenerate."""


class CloudError(QuadgraspError, ValueError):
    """The point cloud is unusable: empty, malformed, no support plane or no object on it."""


class GripperError(QuadgraspError, ValueError):
    """A gripper description is invalid: unknown preset, missing or out-of-range value."""


class ParameterError(QuadgraspError, ValueError):
    """A planning or decomposition parameter is out of its documented range."""


class SimulationError(QuadgraspError, RuntimeError):
    """The physics check could not simulate a trial faithfully (MuJoCo dropped constraints)."""


class PlanningTimeout(QuadgraspError):
    """The time budget of a planning request ran out."""


class Deadline:
    """
    The end of a time budget, checked cooperatively inside long loops (see ``check_deadline``).

    Parameters
    ----------
    end : float
        Absolute ``time.perf_counter()`` seconds at which the budget runs out (``math.inf``:
        none).
    cancelled : threading.Event, optional
        When set, the next check raises at once (a request that gave up on the work).
    budget : float, optional
        The budget in seconds, for the message.

    """

    def __init__(self, end, cancelled=None, budget=None):
        self.end = float(end)
        self.cancelled = cancelled
        self.budget = budget

    def check(self, stage):
        """Raise PlanningTimeout when the budget has run out or the work was cancelled."""
        if self.cancelled is not None and self.cancelled.is_set():
            raise PlanningTimeout(f'the request gave up on the work during {stage}')
        if time.perf_counter() > self.end:
            budget = '' if self.budget is None else f'its {self.budget:g} s '
            raise PlanningTimeout(
                f'planning ran out of {budget}budget during {stage}; give a longer timeout, '
                'a smaller mesh, or fewer surface types')


_AMBIENT = threading.local()

#: Seconds one batch of ``in_batches`` should take, at the rate of the batches before it.
BATCH_SECONDS = 0.005


@contextlib.contextmanager
def deadline_scope(deadline):
    """
    Make ``deadline`` the ambient deadline of this thread while the block runs.

    Loops that are given no deadline of their own (``deadline=None``) check the ambient one: a
    caller that cannot pass a deadline down through every call (the service around
    ``evaluate.evaluate_candidates``) still stops the work in time. Scopes nest.
    """
    previous = getattr(_AMBIENT, 'deadline', None)
    _AMBIENT.deadline = deadline
    try:
        yield deadline
    finally:
        _AMBIENT.deadline = previous


def current_deadline(deadline=None):
    """Return ``deadline`` when given, else this thread's ambient deadline (or None)."""
    if deadline is not None:
        return deadline
    return getattr(_AMBIENT, 'deadline', None)


def _check_one(deadline, stage):
    """Check one deadline (an absolute time or an object with ``check``)."""
    if hasattr(deadline, 'check'):
        deadline.check(stage)
    elif time.perf_counter() > float(deadline):
        raise PlanningTimeout(
            f'the time budget ran out during {stage}; give a longer timeout or a smaller mesh')


def _end_of(deadline):
    """Return the absolute end of one deadline (``inf`` when it has none)."""
    if hasattr(deadline, 'check'):
        end = getattr(deadline, 'end', None)
        return math.inf if end is None else float(end)
    return float(deadline)


def check_deadline(deadline, stage):
    """
    Raise PlanningTimeout when a deadline has passed, or the thread's ambient one.

    ``deadline`` is None, an absolute ``time.perf_counter()`` time in seconds, or an object
    with ``check(stage)`` (``Deadline``, the planner's deadline). The ambient deadline of
    ``deadline_scope`` (a request's budget and cancellation) is checked as well, so work
    given a deadline of its own still stops when its request gives up. ``stage`` names the
    work in the message.
    """
    ambient = getattr(_AMBIENT, 'deadline', None)
    if ambient is not None and ambient is not deadline:
        _check_one(ambient, stage)
    if deadline is not None:
        _check_one(deadline, stage)


def deadline_end(deadline):
    """Return the absolute ``time.perf_counter()`` end of a deadline and the ambient one."""
    ends = [_end_of(d) for d in (deadline, getattr(_AMBIENT, 'deadline', None))
            if d is not None]
    return min(ends, default=math.inf)


def in_batches(count, deadline, stage, work, first, largest=None, plain=None,
               seconds=BATCH_SECONDS):
    """
    Call ``work(lo, hi)`` over ``[0, count)`` in batches, checking the deadline between them.

    With a deadline (``deadline``, or else the thread's ambient one) the first batch holds
    ``first`` items and every later one as many as took about ``seconds`` at the rate measured
    so far (at least 1, at most ``largest`` when given), so that a budget is honoured within
    about one batch whatever an item costs; the deadline is checked before every batch and
    after the last. Without one the batches hold ``plain`` items (None: all in one call).
    ``work`` must not depend on the batching (each item is independent).
    """
    count = int(count)
    deadline = current_deadline(deadline)
    if deadline is None:
        step = count if plain is None else max(1, int(plain))
        for lo in range(0, count, max(step, 1)):
            work(lo, min(count, lo + step))
        return
    lo = 0
    size = max(1, int(first))
    while lo < count:
        check_deadline(deadline, stage)
        hi = min(count, lo + size)
        start = time.perf_counter()
        work(lo, hi)
        rate = (hi - lo) / max(time.perf_counter() - start, 1e-6)
        size = max(1, int(rate * seconds))
        if largest is not None:
            size = min(size, int(largest))
        lo = hi
    check_deadline(deadline, stage)
