"""
The heap of a timed test, frozen as the node freezes its own (``warmup.freeze_heap``).

A full garbage collection walks every object the suite holds alive with the interpreter lock
held: 86 ms was measured during a 3k-face soup's postures in a bare process, more in the
heap of the whole suite, a pause that no deadline check can shorten. The node avoids it by
freezing the objects of its start-up; a test that holds a plan to its budget does the same,
so that it measures the planner's checks and not the suite's garbage. What the timed code
allocates is still collected.
"""

import contextlib
import gc

from quadgrasp_core.warmup import freeze_heap


@contextlib.contextmanager
def served_heap():
    """Freeze the objects alive now for the block (``gc.freeze``), unfreeze them after."""
    freeze_heap()
    try:
        yield
    finally:
        gc.unfreeze()
