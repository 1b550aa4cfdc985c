"""Memory of GraspService under a long mix of requests (issue 13): what the caches may keep."""

import dataclasses
import gc
import time
import weakref

import numpy as np
import pytest
from quadgrasp_core.presentation import shapes
from quadgrasp_core.serving.caches import OBJECT_BYTES_PER_FACE
from quadgrasp_core.serving.parameters import parameter_specs, settings_from_values
from quadgrasp_core.serving.requests import Outcome, PlanRequest
from quadgrasp_core.serving.service import GraspService


@pytest.fixture
def service():
    """Return a GraspService, shut down after the test."""
    service = GraspService()
    yield service
    service.shutdown()


@pytest.fixture(scope='module')
def settings():
    """Return the node's default settings."""
    return settings_from_values({spec.name: spec.default for spec in parameter_specs()})


def _request(vertices, faces, **fields):
    """Return a core PlanRequest of a mesh, in its own frame."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    return PlanRequest(vertices=vertices, faces=faces, n_faces=len(faces),
                       n_vertices=len(vertices), **fields)


def _alive(kind):
    """Return how many objects of a type the garbage collector tracks."""
    gc.collect()
    return sum(1 for o in gc.get_objects() if type(o) is kind)


def test_a_cached_failed_mesh_keeps_no_request_alive(service, settings):
    # Every request on a mesh whose decomposition failed re-raised the cached MeshError, and
    # each raise added the request's frames (with the request and its arrays) to the cached
    # error's traceback: the node's RSS grew by every hostile request of the soak.
    vertices, faces = shapes.sphere(radius=0.03, subdivisions=2)
    vertices = vertices.copy()
    vertices[3] = np.nan
    refs = []
    for _ in range(5):
        request = _request(vertices, faces)
        outcome = service.plan(request, settings)
        assert outcome.code == Outcome.INVALID_MESH and 'NaN' in outcome.message
        refs.append(weakref.ref(request))
        del request, outcome
    gc.collect()
    assert [ref() for ref in refs] == [None] * 5
    (entry,) = service._caches.objects.values()
    assert entry.future.exception().__traceback__ is None


def test_a_timed_out_plan_keeps_no_postures_alive(service, settings):
    # A timed-out plan's future stayed in the plan cache with its PlanningTimeout, whose
    # traceback held the planner's frames: 10k postures of a 5k-face soup each time.
    from quadgrasp_core.grasping.candidates.postures import Posture
    rng = np.random.default_rng(5)
    soup = rng.normal(size=(6000, 3)) * 0.05, np.arange(6000).reshape(-1, 3)
    service.plan(_request(*soup, timeout=0.05), settings)  # its decomposition starts
    end = time.monotonic() + 60.0
    while service.cached_object(*soup, settings) is None and time.monotonic() < end:
        time.sleep(0.05)
    for budget in (0.1, 0.2):  # stopped by the planner (postures, pads or collisions)
        outcome = service.plan(_request(*soup, timeout=budget), settings)
        assert outcome.code == Outcome.TIMED_OUT, outcome.message
        del outcome
    assert _alive(Posture) == 0


def test_an_object_dropped_from_the_entries_is_reused_from_its_plan(service, settings):
    small = dataclasses.replace(settings, cache_size=3)
    meshes = [shapes.sphere(radius=0.02 + 0.001 * k, subdivisions=1) for k in range(6)]
    for mesh in meshes:
        outcome = service.plan(_request(*mesh), small)
        assert outcome.code in (Outcome.SUCCESS, Outcome.NO_FEASIBLE_GRASP), outcome.message
    assert service.cache_counts()['objects'] == 3
    again = service.plan(_request(*meshes[0]), small)
    assert again.cache_hit and again.plan_cache_hit and again.time_decomposition == 0.0


def test_caches_are_bounded_by_bytes_and_dropped_objects_die(service, settings):
    # Plans and selections hold their object: with 64 of each, up to 136 prepared objects
    # stayed alive behind an object cache of 8, whatever their size. The byte bound counts
    # every object alive in the caches once.
    vertices, faces = shapes.sphere(radius=0.03, subdivisions=3)  # 1280 faces, 0.9 MB
    # One object with its plan and selection, as the service estimates them (measured on a
    # service of its own, so that this one starts empty).
    probe = GraspService()
    try:
        assert probe.plan(_request(vertices * 0.9, faces), settings).code == Outcome.SUCCESS
        with probe._lock:
            per_object = probe.cache_bytes() / 1e6
    finally:
        probe.shutdown()
    assert per_object > OBJECT_BYTES_PER_FACE * len(faces) / 1e6
    budget = dataclasses.replace(settings, cache_megabytes=2.5 * per_object)
    prepared = []
    for k in range(6):
        outcome = service.plan(_request(vertices * (1.0 + 0.01 * k), faces), budget)
        assert outcome.code == Outcome.SUCCESS, outcome.message
        prepared.append(weakref.ref(outcome.result.graspable))
        del outcome
    assert service.cache_counts()['objects'] == 2
    with service._lock:
        assert service.cache_bytes() <= budget.cache_megabytes * 1e6
    gc.collect()
    assert [ref() is not None for ref in prepared] == [False] * 4 + [True] * 2
    # a single object over the budget is still kept (and answered from)
    tiny = dataclasses.replace(settings, cache_megabytes=1.0)
    service.shrink(tiny)
    assert service.cache_counts()['objects'] == 1
    outcome = service.plan(_request(vertices * 1.05, faces), tiny)
    assert outcome.code == Outcome.SUCCESS and outcome.cache_hit
