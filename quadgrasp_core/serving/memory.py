"""
Giving the heap back to the system after a huge request (glibc's ``malloc_trim``; no ROS).

rclpy deserialises a request into Python objects before the callback runs (about 330 bytes
per triangle with its vertices); when they are freed, glibc keeps most of the pages (RSS stayed
190 MB up per refused 2M-face request, growing with each one). ``MemoryRelease.soon`` starts a
timer ``RELEASE_DELAY`` after the answer (the callback has returned and dropped the message by
then) that collects garbage and calls ``malloc_trim(0)``; requests in a row share one timer.
On another C library nothing is trimmed (only the garbage is collected).
"""

import ctypes
import ctypes.util
import gc
import threading

# A request of more triangles than this (or three times as many vertices) is followed by
# giving its memory back to the system.
RELEASE_FACES = 100000
# Seconds after such a request's answer that the memory is given back.
RELEASE_DELAY = 0.5

try:  # glibc's malloc_trim (absent on other C libraries: then nothing is trimmed)
    _LIBC = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
    _LIBC.malloc_trim.argtypes = [ctypes.c_size_t]
except (OSError, AttributeError):  # pragma: no cover - not glibc
    _LIBC = None


def is_huge(n_faces, n_vertices):
    """Return True when a request of this size is followed by a memory release."""
    return n_faces > RELEASE_FACES or n_vertices > 3 * RELEASE_FACES


class MemoryRelease:
    """One pending release at a time (see the module docstring)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._timer = None

    def soon(self):
        """Start the release timer unless one is pending."""
        with self._lock:
            if self._timer is not None:
                return
            self._timer = threading.Timer(RELEASE_DELAY, self._release)
            self._timer.daemon = True
            self._timer.start()

    def _release(self):
        """Collect garbage and return free heap pages to the system (timer thread)."""
        with self._lock:
            self._timer = None
        gc.collect()
        if _LIBC is not None:
            _LIBC.malloc_trim(0)
