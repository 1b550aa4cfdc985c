"""
``GraspService``: prepared objects and plans cached for many requests, on worker threads.

The node (``quadgrasp_ros.grasp_planner``) hands every request to ``GraspService.plan`` and
every topic mesh to ``GraspService.receive_mesh``; nothing here knows ROS.

Caches (both least recently used, both keyed by content, never by object identity):

- objects: ``(mesh digest, decomposition parameters)`` to a future of the
  ``objects.GraspableObject`` (a decomposition runs once per mesh, in the background; a
  request that arrives while it runs waits for the same future). ``object_id`` names are
  aliases of a mesh; the last topic mesh is kept too.
- plans: ``(object key, gripper, candidate parameters)`` to a future of the evaluated
  candidates in the object's own frame (``planner.evaluate_candidates``). A request that
  differs only in ``mesh_pose``, header, support plane, approach, gravity, mass or ranking
  metric reuses them and runs only the selection stage (``ranking.select_grasps``), with its
  pose context brought into the mesh frame; the response adapter applies the mesh pose.

Bounds: at most ``cache_size`` object entries, ``plan_cache_size`` plans and as many
selections, and together at most ``cache_megabytes`` (estimated: ``OBJECT_BYTES_PER_FACE`` per
triangle of every object alive in them, ``GRASP_BYTES`` plus the wrenches per cached grasp).
Plans and selections hold their object: one dropped from the object entries but held by a
plan is reused from it (no decomposition); over the byte bound, plans and selections of such
objects go first, then the least recently used objects with theirs. A failed future stays
cached without the frames of its error (``workers.detached``), and a request re-raises a copy
of the error (``workers.fresh_copy``), never the cached one.

Failures never raise out of ``plan``: every outcome carries an ``Outcome`` code and a message
saying what was wrong and what to change.

Load (a burst of expensive requests must not lock cheap ones out):

- A plan runs under its request's deadline (``errors.deadline_scope``): the ray casts, contact
  patches and clustering inside it check it between batches, so a timed-out plan frees its
  thread within about 10 ms of the deadline. A request that gives up waiting (deadline,
  shutdown) cancels its job: still queued, it never starts; running, it stops at its next
  check (unless another request waits for the same plan).
- The planning queue is bounded (``PLANNING_QUEUE`` jobs waiting for a thread); a request that
  finds it full is answered ``Outcome.BUSY`` at once, with a retry hint, instead of waiting.
- Cheap requests need no planning thread: a cached plan is only selected from, on the
  request's own thread. A plan on an object with at most ``QUICK_REGIONS`` regions (any real
  object; a triangle soup has one region per face) goes to the ``QUICK_THREADS`` quick planner
  when every planning thread is taken, so it never waits behind a burst of expensive ones.
- Decompositions are bounded by ``max_mesh_faces`` and run on their own threads (cheap
  requests on cached objects never wait for them); a finished one stays cached even when its
  request has timed out, so a retry finds it. Their queue is bounded too
  (``DECOMPOSITION_QUEUE``; topic meshes are always queued).
"""

import collections
import concurrent.futures
import ctypes
import ctypes.util
import dataclasses
import gc
import threading
import time
import traceback

import numpy as np
from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.errors import Deadline, deadline_scope, GripperError, MeshError
from quadgrasp_core.errors import ParameterError, PlanningTimeout
from quadgrasp_core.grasping import planner
from quadgrasp_core.grasping import ranking
from quadgrasp_core.grasping.rejections import no_grasp_explanation, no_surface_explanation
from quadgrasp_core.grasping.rejections import success_message
from quadgrasp_core.grasping.support import support_plane_from_coefficients, SupportPlane
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.serving.database import GraspDatabase, serve_from_database
from quadgrasp_core.serving.requests import Outcome, PlanOutcome, RequestFailure
from quadgrasp_core.serving.workers import fresh_copy, Workers, WorkersBusy

# Threads that run decompositions: a new mesh is decomposed while others are planned on.
DECOMPOSITION_THREADS = 2
# Threads that run plans (the GIL interleaves them; numpy, numba and fcl release it).
PLANNING_THREADS = 4
# Plans that may wait for a planning thread; one more is answered BUSY.
PLANNING_QUEUE = 8
# The quick planner: threads for plans on objects of at most QUICK_REGIONS regions when every
# planning thread is busy (a real object has 5-100 regions, a triangle soup one per face).
QUICK_THREADS = 1
QUICK_REGIONS = 500
# Decompositions that may wait for a decomposition thread; one more is answered BUSY.
DECOMPOSITION_QUEUE = 8
# A request of more triangles than this (or three times as many vertices) is followed by
# giving its memory back to the system (see GraspService._release_memory_soon).
RELEASE_FACES = 100000
# Seconds after such a request's answer that the memory is given back.
RELEASE_DELAY = 0.5
# Seconds a BUSY answer tells the client to wait before calling again (timed-out plans free
# their threads within about 10 ms of their deadline, so the queue drains quickly).
BUSY_RETRY = 1.0
# A mesh may have at most this many vertices per allowed triangle (max_mesh_faces): a triangle
# soup has 3; more means unused vertices that would only cost conversion time.
MAX_VERTICES_PER_FACE = 3
# Slice, in seconds, in which a waiting request checks whether the service is shutting down.
WAIT_SLICE = 0.05
# The same for a request that can be cancelled (``PlanRequest.cancel``): how soon it notices.
CANCEL_SLICE = 0.01
# Decimals of the mesh-frame directions of a request's context (unit vectors): 1e-12 is far
# below any physical effect and above the round-off of turning them by the mesh pose.
CONTEXT_DIGITS = 12
# Seconds of a request's budget kept for answering after the work (building the response,
# logging, the executor's hand-over): the work's own deadline is this much earlier (at most
# half the budget).
RESPONSE_RESERVE = 0.01
# Seconds a plan may run past its request's deadline before the request gives up on it (the
# planner checks the deadline itself between candidates; this only covers a stage in flight).
PLAN_GRACE = 1.0
# Bytes a prepared object holds per triangle of its mesh, an estimate for the byte bound of the
# caches: the decomposition's arrays (about 120 B), the ray scene and the collision BVH built on
# the first plan (about 190 B; the box cull's chunk hierarchy adds 22 B), Python objects of its
# regions and the allocator's share (RSS of the node per object of 5k-82k faces: 600-700 B per
# face after a plan, measured before the chunk hierarchy).
OBJECT_BYTES_PER_FACE = 700
# Bytes of one cached grasp besides its wrench array (its contacts, poses, Python objects:
# tracemalloc of the can, ellipsoid and box plans: 4.3-4.5 kB with 960 B of wrenches).
GRASP_BYTES = 3500
# Bytes of one verdict of a cached plan (a dict entry of a tuple key and a string).
VERDICT_BYTES = 200

try:  # glibc's malloc_trim (absent on other C libraries: then nothing is trimmed)
    _LIBC = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
    _LIBC.malloc_trim.argtypes = [ctypes.c_size_t]
except (OSError, AttributeError):  # pragma: no cover - not glibc
    _LIBC = None


def _succeeded(future):
    """Return True when ``future`` finished with a result (not cancelled, no exception)."""
    return future.done() and not future.cancelled() and future.exception() is None


def _grasps_bytes(grasps):
    """Return the estimated bytes of cached grasps (``GRASP_BYTES`` plus their wrenches)."""
    return sum(GRASP_BYTES + getattr(getattr(g, 'wrenches', None), 'nbytes', 0) for g in grasps)


@dataclasses.dataclass
class _Entry:
    """A cached prepared object (possibly still being prepared) of one mesh."""

    key: tuple
    label: str
    n_faces: int
    future: concurrent.futures.Future
    seconds: float = 0.0


@dataclasses.dataclass(frozen=True)
class MeshSource:
    """A mesh to plan on: arrays, content hash and a label for log lines."""

    vertices: object
    faces: object
    digest: str
    label: str


class GraspService:
    """
    Object and plan caches with their worker threads (see the module docstring).

    The constructor starts daemon threads and returns at once. ``shutdown`` stops them and
    makes waiting requests answer INTERNAL_ERROR ("shutting down") within ``WAIT_SLICE``.
    ``on_prepare(label, n_faces, digest)``, when given, is called each time a mesh starts
    being prepared (the node logs it).
    """

    def __init__(self, on_prepare=None):
        self._on_prepare = on_prepare
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._objects = collections.OrderedDict()
        self._aliases = collections.OrderedDict()
        self._plans = collections.OrderedDict()
        self._selections = collections.OrderedDict()
        self._topic_mesh = None
        self._topic_error = None
        self._grasp_database = None
        self._release_timer = None
        self._decomposers = Workers(DECOMPOSITION_THREADS, 'quadgrasp-decompose',
                                    DECOMPOSITION_QUEUE)
        self._planners = Workers(PLANNING_THREADS, 'quadgrasp-plan', PLANNING_QUEUE)
        self._quick = Workers(QUICK_THREADS, 'quadgrasp-plan-quick', PLANNING_QUEUE)

    # ---- meshes ----

    @staticmethod
    def size_error(n_faces, n_vertices, max_faces, what='the mesh'):
        """Return the MESH_TOO_LARGE message for a mesh over the limits, or '' within them."""
        if n_faces > max_faces:
            return (f'{what} has {n_faces} triangles, more than max_mesh_faces = {max_faces}: '
                    'simplify it (e.g. quadric decimation) or raise the parameter '
                    'max_mesh_faces')
        if n_vertices > MAX_VERTICES_PER_FACE * max_faces:
            return (f'{what} has {n_vertices} vertices, more than {MAX_VERTICES_PER_FACE} per '
                    f'allowed triangle (max_mesh_faces = {max_faces}): drop unused vertices '
                    'or raise max_mesh_faces')
        return ''

    def receive_mesh(self, vertices, faces, settings):
        """
        Keep a mesh received on the topic and start preparing it in the background.

        ``vertices`` (n, 3) float64 metres, ``faces`` (m, 3) int64. Returns ``(entry, hit)``:
        the cache entry (its ``future`` gives the object) and whether it was cached already.
        """
        digest = mesh_digest(vertices, faces)
        source = MeshSource(vertices, faces, digest, f'topic mesh {digest[:8]}')
        with self._lock:
            self._topic_mesh = source
            self._topic_error = None
        return self._entry(source, settings, force=True)

    def reject_topic_mesh(self, code, message):
        """Forget the topic mesh: requests without a mesh get this code and message."""
        with self._lock:
            self._topic_mesh = None
            self._topic_error = (Outcome(code), message)

    def _entry(self, source, settings, force=False):
        """
        Return ``(entry, hit)`` of a mesh, starting its preparation when it has none.

        Raises ``RequestFailure`` BUSY when the decomposition queue is full (unless ``force``).
        """
        key = (source.digest, settings.decomposition_key)
        with self._lock:
            entry = self._objects.get(key)
            if entry is not None:
                future = entry.future
                failed = future.done() and future.exception() is not None and (
                    not isinstance(future.exception(), MeshError))
                if not failed:
                    self._objects.move_to_end(key)
                    return entry, future.done()
            held = self._held_object(key)
            if held is not None:  # dropped from the objects, alive in a cached plan: reused
                entry = _Entry(key, source.label, len(source.faces),
                               concurrent.futures.Future())
                entry.future.set_result(held)
                self._objects[key] = entry
                self._evict(settings)
                return entry, True
            entry = _Entry(key, source.label, len(source.faces), None)
            try:
                entry.future = self._decomposers.submit(
                    self._prepare, entry, source, settings.decomposition, force=force)
            except WorkersBusy as exc:
                raise self._busy('decompositions', exc) from None
            self._objects[key] = entry
            self._evict(settings)
        if self._on_prepare is not None:
            self._on_prepare(source.label, len(source.faces), source.digest)
        return entry, False

    @staticmethod
    def _prepare(entry, source, params):
        """Prepare the object of a cache entry (runs on a worker thread)."""
        start = time.perf_counter()
        try:
            return GraspableObject.from_mesh(source.vertices, source.faces, params,
                                             name=source.label, all_vertices_finite=True)
        finally:
            entry.seconds = time.perf_counter() - start

    def _held_object(self, key):
        """Return the object of ``key`` held by a cached plan or selection, or None (locked)."""
        for plan_key, job in reversed(self._plans.items()):
            if plan_key[0] == key and _succeeded(job):
                return job.result().graspable
        for selection_key, result in reversed(self._selections.items()):
            if selection_key[0][0] == key:
                return result.graspable
        return None

    def _evict(self, settings):
        """
        Drop least recently used entries beyond the cache bounds (caller holds the lock).

        Counts first (objects, aliases, plans, selections: a plan may outlive its object's
        entry, and the object is then reused from it); then bytes: plans and selections whose
        object has no entry go first, then the least recently used objects with their plans
        and selections, until ``cache_bytes`` is within ``cache_megabytes`` (the newest
        object is always kept).
        """
        while len(self._objects) > settings.cache_size:
            self._objects.popitem(last=False)
        while len(self._aliases) > settings.cache_size:
            self._aliases.popitem(last=False)
        while len(self._plans) > settings.plan_cache_size:
            self._plans.popitem(last=False)
        while len(self._selections) > settings.plan_cache_size:
            self._selections.popitem(last=False)
        budget = settings.cache_megabytes * 1e6
        while self.cache_bytes() > budget:
            orphans = ([k for k in self._plans if k[0] not in self._objects]
                       + [k for k in self._selections if k[0][0] not in self._objects])
            if orphans:
                for key in orphans:
                    self._plans.pop(key, None)
                    self._selections.pop(key, None)
            elif len(self._objects) > 1:
                self._drop_object(next(iter(self._objects)))
            elif len(self._selections) > 1:
                self._selections.popitem(last=False)
            elif len(self._plans) > 1:
                self._plans.popitem(last=False)
            else:
                break  # the newest object alone is over the budget: it is kept

    def _drop_object(self, key):
        """Drop an object and the plans and selections made on it (caller holds the lock)."""
        self._objects.pop(key, None)
        for plan_key in [k for k in self._plans if k[0] == key]:
            del self._plans[plan_key]
        for selection_key in [k for k in self._selections if k[0][0] == key]:
            del self._selections[selection_key]

    def cache_bytes(self):
        """
        Return the estimated bytes held by the caches (objects, plans, selections).

        Every object alive in them counts once, ``OBJECT_BYTES_PER_FACE`` per triangle (one
        being prepared by its mesh's triangles, a failed one nothing); plans and selections
        ``GRASP_BYTES`` plus the wrench array per grasp and ``VERDICT_BYTES`` per verdict.
        Call with the lock held, or for a snapshot.
        """
        total = 0
        objects = {}
        for entry in self._objects.values():
            future = entry.future
            if not future.done():
                total += OBJECT_BYTES_PER_FACE * entry.n_faces
            elif _succeeded(future):
                objects[id(future.result())] = future.result()
        for job in self._plans.values():
            if _succeeded(job):
                result = job.result()
                objects[id(result.graspable)] = result.graspable
                total += _grasps_bytes(result.candidates) + VERDICT_BYTES * len(result.verdicts)
        for result in self._selections.values():
            objects[id(result.graspable)] = result.graspable
            total += _grasps_bytes(result.grasps)
        return total + sum(OBJECT_BYTES_PER_FACE * len(graspable.mesh.faces)
                           for graspable in objects.values() if graspable is not None)

    def cache_counts(self):
        """Return the entries of the caches: ``{'objects', 'aliases', 'plans', 'selections'}``."""
        with self._lock:
            return {'objects': len(self._objects), 'aliases': len(self._aliases),
                    'plans': len(self._plans), 'selections': len(self._selections)}

    def shrink(self, settings):
        """Apply smaller cache sizes at once (after a parameter change)."""
        with self._lock:
            self._evict(settings)

    def _database(self, path):
        """Return the grasp database of ``path``, opened once (read-only)."""
        with self._lock:
            if self._grasp_database is None or self._grasp_database.path != path:
                self._grasp_database = GraspDatabase(path, readonly=True)
            return self._grasp_database

    def cached_object(self, vertices, faces, settings):
        """Return the prepared object of a mesh when it is cached and ready, else None."""
        key = (mesh_digest(vertices, faces), settings.decomposition_key)
        with self._lock:
            entry = self._objects.get(key)
        if entry is None or not entry.future.done() or entry.future.exception() is not None:
            return None
        return entry.future.result()

    def _source(self, request, settings):
        """Return the mesh a request plans on (inline, by object_id, or the topic's)."""
        object_id = request.object_id
        if request.vertices is not None:
            digest = mesh_digest(request.vertices, request.faces)
            source = MeshSource(request.vertices, request.faces, digest,
                                object_id or digest[:8])
        else:
            with self._lock:
                source = self._aliases.get(object_id) if object_id else None
                if source is not None:
                    self._aliases.move_to_end(object_id)
                else:
                    source = self._topic_mesh
                topic_error = self._topic_error
            if source is None and topic_error is not None:
                raise RequestFailure(*topic_error)
            if source is None:
                named = f'no mesh is cached under object_id {object_id!r}, ' if object_id else ''
                raise RequestFailure(
                    Outcome.NO_MESH,
                    f'the request has no mesh, {named}and no mesh was received on the mesh '
                    'topic: send the mesh in the request or publish it on the mesh topic')
            if object_id:
                source = dataclasses.replace(source, label=object_id)
        if object_id:
            with self._lock:
                self._aliases[object_id] = source
                self._aliases.move_to_end(object_id)
                self._evict(settings)
        return source

    # ---- plans ----

    def plan(self, request, settings):
        """
        Serve one ``PlanRequest`` with the given ``Settings``; never raises.

        Returns a ``PlanOutcome`` (code, message, the plan in the object's frame, the pose).
        """
        start = time.perf_counter()
        outcome = PlanOutcome(Outcome.INTERNAL_ERROR, '', translation=request.translation,
                              rotation=request.rotation, label=request.object_id or '?',
                              n_faces=request.n_faces)
        try:
            self._plan(request, settings, outcome, start)
        except RequestFailure as exc:
            outcome.code, outcome.message = exc.code, str(exc)
        except MeshError as exc:
            outcome.code, outcome.message = Outcome.INVALID_MESH, f'invalid mesh: {exc}'
        except (GripperError, ParameterError) as exc:
            outcome.code, outcome.message = Outcome.INVALID_REQUEST, f'invalid request: {exc}'
        except PlanningTimeout as exc:
            outcome.code = Outcome.TIMED_OUT
            outcome.message = (f'timed out: {exc}; send a larger timeout (or raise '
                               'default_timeout); a finished decomposition stays cached for '
                               'the next call')
        except Exception as exc:
            outcome.code = Outcome.INTERNAL_ERROR
            outcome.message = (f'internal error: {type(exc).__name__}: {exc}\n'
                               f'{traceback.format_exc()}')
        outcome.time_total = time.perf_counter() - start
        if request.n_faces > RELEASE_FACES or request.n_vertices > 3 * RELEASE_FACES:
            self._release_memory_soon()
        return outcome

    def _release_memory_soon(self):
        """
        Give the memory of a huge request back to the system once its message is freed.

        rclpy deserialises a request into Python objects before the callback runs (about
        330 bytes per triangle with its vertices); when they are freed, glibc keeps most of the
        pages (RSS stayed 190 MB up per refused 2M-face request, growing with each one). A
        timer ``RELEASE_DELAY`` after the answer (the callback has returned and dropped the
        message by then) collects garbage and calls ``malloc_trim(0)``; requests in a row
        share one timer.
        """
        with self._lock:
            if self._release_timer is not None:
                return
            self._release_timer = threading.Timer(RELEASE_DELAY, self._release_memory)
            self._release_timer.daemon = True
            self._release_timer.start()

    def _release_memory(self):
        """Collect garbage and return free heap pages to the system (timer thread)."""
        with self._lock:
            self._release_timer = None
        gc.collect()
        if _LIBC is not None:
            _LIBC.malloc_trim(0)

    def _plan(self, request, settings, outcome, start):
        """Fill ``outcome`` for a request (raises what ``plan`` maps to codes)."""
        if request.vertices is not None:
            error = self.size_error(request.n_faces, request.n_vertices,
                                    settings.max_mesh_faces)
            if error:
                raise RequestFailure(Outcome.MESH_TOO_LARGE, error)
        gripper = settings.gripper.with_overrides(**request.gripper_overrides)
        timeout = request.timeout or settings.default_timeout
        changes = {}
        if request.max_grasps > 0:
            changes['max_grasps'] = int(request.max_grasps)
        if request.min_quality is not None:
            changes['min_quality'] = request.min_quality
        if request.surface_types is not None:
            changes['surface_types'] = request.surface_types
        changes.update(self._context(request, settings))
        params = dataclasses.replace(settings.plan_params, **changes)
        outcome.gripper, outcome.e_n_model = gripper, params.e_n_model
        # The work ends RESPONSE_RESERVE before the budget: answering takes time too.
        deadline = time.monotonic() + timeout - min(RESPONSE_RESERVE, 0.5 * timeout)
        if settings.grasp_database:
            with self._lock:
                topic = self._topic_mesh.digest if self._topic_mesh is not None else None
            if serve_from_database(self._database(settings.grasp_database), request,
                                   settings, gripper, params, outcome, topic_digest=topic):
                return

        source = self._source(request, settings)
        outcome.label, outcome.n_faces = source.label, len(source.faces)
        entry, hit = self._entry(source, settings)
        outcome.cache_hit = hit
        graspable = self._wait(
            entry.future, deadline,
            f'the decomposition of the {len(source.faces)}-face mesh took more than '
            f'{timeout:g} s', request.cancel)
        outcome.time_decomposition = 0.0 if hit else float(entry.seconds)
        key = (entry.key, gripper, params.candidate_key())
        with self._lock:
            job = self._plans.get(key)
            fresh = job is None or (job.done() and not _succeeded(job))
            if fresh:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise PlanningTimeout(f'no time left for planning after the '
                                          f'decomposition (budget {timeout:g} s)')
                job = self._submit_plan(graspable, gripper, params, deadline, timeout)
                if entry.key in self._objects:  # not when its object was dropped meanwhile
                    self._plans[key] = job
                    self._evict(settings)
            else:
                self._plans.move_to_end(key)
            job.waiters += 1
        outcome.plan_cache_hit = not fresh and job.done()
        try:
            evaluated = self._wait(job, deadline + PLAN_GRACE,
                                   f'planning took more than {timeout:g} s', request.cancel)
        finally:
            self._leave(job)
        if request.on_candidates is not None:
            try:
                request.on_candidates(evaluated, gripper)
            except Exception:  # progress feedback only: never fails the plan
                pass
        result = self._select(key, evaluated, gripper, params, deadline, timeout, settings)
        outcome.result = result
        counts = result.counts
        if result.grasps:
            outcome.code = Outcome.SUCCESS
            outcome.message = success_message(len(result.grasps), counts, result.warning)
        elif counts['surfaces_graspable'] == 0:
            outcome.code = Outcome.NO_SUITABLE_SURFACE
            outcome.message = no_surface_explanation(graspable.regions, params.surface_types,
                                                     params.max_curvature)
        else:
            outcome.code = Outcome.NO_FEASIBLE_GRASP
            outcome.message = no_grasp_explanation(counts, gripper.max_opening,
                                                   params.max_curvature, params.min_quality)

    def _select(self, key, evaluated, gripper, params, deadline, timeout, settings):
        """Return the selection of a request's context, cached by its mesh-frame parameters."""
        selection_key = (key, params)
        with self._lock:
            result = self._selections.get(selection_key)
            if result is not None:
                self._selections.move_to_end(selection_key)
                return result
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            raise PlanningTimeout(f'no time left to select grasps (budget {timeout:g} s)')
        result = ranking.select_grasps(evaluated, gripper, params, timeout=remaining)
        with self._lock:
            if key[0] in self._objects:  # not when its object was dropped meanwhile
                self._selections[selection_key] = result
                self._evict(settings)
        return result

    def _submit_plan(self, graspable, gripper, params, deadline, timeout):
        """
        Return the future of a new plan job, with ``waiters`` and ``cancel`` (caller locks).

        The job goes to a planning thread; on an object with at most ``QUICK_REGIONS`` regions
        to the quick planner when no planning thread is idle. Raises ``RequestFailure`` BUSY
        when the queue it would join is full.
        """
        cancel = threading.Event()
        pool = self._planners
        if self._planners.idle == 0 and len(graspable.regions) <= QUICK_REGIONS:
            pool = self._quick
        try:
            job = pool.submit(self._evaluate, graspable, gripper, params, deadline, timeout,
                              cancel)
        except WorkersBusy as exc:
            raise self._busy('plans', exc) from None
        job.cancel_event = cancel
        job.waiters = 0
        return job

    def _leave(self, job):
        """Stop waiting for a plan job; cancel it when no request waits for it any more."""
        with self._lock:
            job.waiters -= 1
            if job.waiters > 0 or job.done():
                return
            job.cancel_event.set()
            job.cancel()
            for key, other in list(self._plans.items()):
                if other is job:
                    del self._plans[key]

    @staticmethod
    def _busy(what, exc):
        """Return the BUSY failure of a full queue."""
        return RequestFailure(
            Outcome.BUSY,
            f'busy: {exc.queued} {what} already wait for the {exc.count} threads; nothing was '
            f'planned: call again in {BUSY_RETRY:g} s (requests on a cached object and plan '
            'are answered at once)')

    @staticmethod
    def _evaluate(graspable, gripper, params, deadline, timeout, cancel):
        """Evaluate the candidates with the time left before the deadline (worker thread)."""
        remaining = deadline - time.monotonic()
        if remaining <= 0.0 or cancel.is_set():
            raise PlanningTimeout('the request waited for a free planner past its deadline')
        # The same deadline on perf_counter's clock, for the checks inside the stages.
        end = time.perf_counter() + remaining
        with deadline_scope(Deadline(end, cancel, timeout)):
            return planner.evaluate_candidates(graspable, gripper, params=params,
                                               timeout=remaining)

    @staticmethod
    def _context(request, settings):
        """
        Return the PlanParams changes of a request's execution context, in the mesh frame.

        The support plane, approach direction and gravity come in the request's frame
        (``header.frame_id``); the mesh pose (``translation``, ``rotation``) maps them into the
        mesh frame the planner works in.
        """
        rotation = np.asarray(request.rotation, dtype=np.float64)
        translation = np.asarray(request.translation, dtype=np.float64)

        def in_mesh_frame(vector):
            # Rounded to CONTEXT_DIGITS, so that the same context under another pose (a turn
            # about gravity, a translation) gives the same parameters: a selection cache hit.
            return tuple(np.round(rotation.T @ np.asarray(vector, float), CONTEXT_DIGITS) + 0.0)

        changes = {}
        plane = settings.support_plane
        if request.support_plane is not None:
            plane = support_plane_from_coefficients(request.support_plane)
        if plane is not None:
            moved = plane.expressed_in(translation, rotation)
            changes['support_plane'] = SupportPlane.from_coefficients(
                np.round(moved.coefficients, CONTEXT_DIGITS) + 0.0)
        approach = request.approach_direction or settings.approach_direction
        if approach is not None:
            changes['approach_direction'] = in_mesh_frame(approach)
        if request.max_approach_angle is not None:
            changes['max_approach_angle'] = request.max_approach_angle
        if request.gravity is not None:
            changes['gravity'] = in_mesh_frame(request.gravity)
        elif plane is None:
            changes['gravity'] = in_mesh_frame(settings.gravity)
        if request.mass is not None:
            changes['mass'] = request.mass
        if request.center_of_mass is not None:
            changes['center_of_mass'] = request.center_of_mass
        if request.metric is not None:
            changes['metric'] = request.metric
        if request.obstacles:  # already in the mesh frame (PlanRequest.obstacles)
            changes['obstacles'] = tuple(request.obstacles)
        return changes

    def _wait(self, future, deadline, what, cancel=None):
        """
        Return a future's result, raising PlanningTimeout at the deadline or at shutdown.

        ``cancel`` (the request's ``threading.Event`` or None): when set, give up within
        ``CANCEL_SLICE`` (``RequestFailure`` TIMED_OUT); the caller's ``_leave`` then cancels a
        plan job no other request waits for.
        """
        slice_ = WAIT_SLICE if cancel is None else CANCEL_SLICE
        while True:
            remaining = deadline - time.monotonic()
            if cancel is not None and cancel.is_set():
                raise RequestFailure(Outcome.TIMED_OUT, 'cancelled by the caller: the work '
                                     'stopped (a decomposition in flight stays cached)')
            if remaining <= 0.0:
                raise PlanningTimeout(what)
            if self._closing.is_set():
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

    def shutdown(self):
        """Stop the worker threads; waiting requests answer at once."""
        self._closing.set()
        self._decomposers.shutdown()
        self._planners.shutdown()
        self._quick.shutdown()
