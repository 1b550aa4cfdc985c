"""
Lazily computed attributes of immutable objects, built once under a lock (one rule for all).

``lazy`` turns a method without arguments into an attribute computed on first access and kept
on the instance; ``keyed`` does the same for a method of one hashable argument, one value per
argument. Each attribute has its own lock, so two threads never compute the same value twice
and one slow attribute does not hold up another. Values live in the instance's ``__dict__``:
an object that is no longer referenced takes them along (no module-global cache).
"""

import functools
import threading

# Guards the creation of an instance's per-attribute locks (held for a dict lookup only).
_LOCKS_LOCK = threading.Lock()


def _lock(instance, name):
    """Return the lock of attribute ``name`` of ``instance`` (created on first use)."""
    locks = instance.__dict__.get('_caching_locks')
    if locks is None or name not in locks:
        with _LOCKS_LOCK:
            locks = instance.__dict__.setdefault('_caching_locks', {})
            locks.setdefault(name, threading.Lock())
    return locks[name]


class lazy:  # noqa: N801 (used as a decorator, like functools.cached_property)
    """Decorate a method without arguments: computed once per instance, under a lock."""

    def __init__(self, method):
        self.method = method
        self.slot = f'_lazy_{method.__name__}'
        functools.update_wrapper(self, method)

    def __set_name__(self, owner, name):
        self.slot = f'_lazy_{name}'

    def __get__(self, instance, owner=None):
        if instance is None:
            return self
        values = instance.__dict__
        if self.slot in values:
            return values[self.slot]
        with _lock(instance, self.slot):
            if self.slot not in values:
                values[self.slot] = self.method(instance)
            return values[self.slot]


def keyed(method):
    """Decorate a method of one hashable argument: one value per argument, under a lock."""
    slot = f'_keyed_{method.__name__}'

    @functools.wraps(method)
    def wrapper(instance, key):
        values = instance.__dict__.setdefault(slot, {})
        if key in values:
            return values[key]
        with _lock(instance, slot):
            if key not in values:
                values[key] = method(instance, key)
            return values[key]
    return wrapper
