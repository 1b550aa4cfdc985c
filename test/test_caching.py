"""caching.lazy / caching.keyed (once per instance, thread-safe, freed with it) and Registry."""

import gc
import threading
import time
import weakref

import pytest
from quadgrasp_core import caching
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.registry import Registry

THREADS = 8


class _Value:
    """A weak-referenceable value, to see when the cache lets it go."""

    def __init__(self, number):
        self.number = number


class _Counted:
    """Counts how often each attribute is computed; the computation is slow on purpose."""

    def __init__(self, seed):
        self.seed = seed
        self.calls = {'lazy': 0, 'keyed': {}}
        self.lock = threading.Lock()

    @caching.lazy
    def value(self):
        with self.lock:
            self.calls['lazy'] += 1
        time.sleep(0.02)  # wide window for a second thread to come in
        return _Value(self.seed * 10)

    @caching.keyed
    def scaled(self, factor):
        with self.lock:
            self.calls['keyed'][factor] = self.calls['keyed'].get(factor, 0) + 1
        time.sleep(0.02)
        return _Value(self.seed * factor)


def _in_threads(function):
    """Return what ``function()`` returned in THREADS threads started together."""
    barrier = threading.Barrier(THREADS)
    results = [None] * THREADS

    def run(i):
        barrier.wait()
        results[i] = function()
    threads = [threading.Thread(target=run, args=(i,)) for i in range(THREADS)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return results


def test_lazy_is_computed_once_under_concurrent_access():
    item = _Counted(3)
    values = _in_threads(lambda: item.value)
    assert item.calls['lazy'] == 1
    assert all(v is values[0] for v in values) and values[0].number == 30
    assert item.value is values[0] and item.calls['lazy'] == 1


def test_keyed_is_computed_once_per_argument_under_concurrent_access():
    item = _Counted(2)
    values = _in_threads(lambda: (item.scaled(5), item.scaled(7)))
    assert item.calls['keyed'] == {5: 1, 7: 1}
    assert all(a is values[0][0] and b is values[0][1] for a, b in values)
    assert (values[0][0].number, values[0][1].number) == (10, 14)


def test_values_belong_to_their_instance():
    first, second = _Counted(1), _Counted(2)
    assert first.value.number == 10 and second.value.number == 20
    assert first.scaled(3).number == 3 and second.scaled(3).number == 6
    assert first.calls['lazy'] == second.calls['lazy'] == 1


def test_values_are_freed_with_their_instance():
    item = _Counted(4)
    owner = weakref.ref(item)
    lazy_value, keyed_value = weakref.ref(item.value), weakref.ref(item.scaled(2))
    assert lazy_value() is not None and keyed_value() is not None
    del item
    gc.collect()
    assert owner() is None and lazy_value() is None and keyed_value() is None


def test_registry_keeps_registration_order_and_rejects_duplicates():
    registry = Registry('ranking metric')

    @registry.register('zeta')
    def zeta():
        return 'z'
    registry.register('alpha', 'a')
    registry.register('mid', 'm')
    assert registry.names() == ('zeta', 'alpha', 'mid') and list(registry) == list(
        registry.names())
    assert registry['zeta'] is zeta and len(registry) == 3 and 'alpha' in registry
    with pytest.raises(ParameterError, match="ranking metric named 'alpha' is already"):
        registry.register('alpha', 'again')
    assert registry['alpha'] == 'a'
    registry.register('alpha', 'replaced', replace=True)
    assert registry['alpha'] == 'replaced' and registry.names() == ('zeta', 'alpha', 'mid')
    for bad in ('', None, 3):
        with pytest.raises(ParameterError, match='non-empty string name'):
            registry.register(bad, 'x')


def test_registry_unknown_name_lists_the_known_ones():
    registry = Registry('posture generator')
    with pytest.raises(ParameterError, match='unknown posture generator .plane.; known: none'):
        registry['plane']
    registry.register('plane', 1)
    registry.register('cylinder', 2)
    with pytest.raises(ParameterError) as error:
        registry['torus']
    assert str(error.value) == "unknown posture generator 'torus'; known: plane, cylinder"
    registry.unregister('plane')
    assert registry.items() == (('cylinder', 2),)
    with pytest.raises(ParameterError, match='known: cylinder'):
        registry.unregister('plane')
