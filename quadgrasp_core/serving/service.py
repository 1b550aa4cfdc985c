"""
``GraspService``: prepared objects and plans cached for many requests, on worker threads.

The node hands every request to ``GraspService.plan`` and every topic mesh to
``GraspService.receive_mesh``; nothing here knows ROS. Objects and evaluated candidates are
cached by content (``serving.caches``), so a request that changes only the pose, context,
obstacles or metric runs only the selection stage. ``plan`` never raises: every outcome carries
an ``Outcome`` code and a message. Plans run under their request's deadline on bounded queues
(``Outcome.BUSY`` when full); cheap requests never wait behind expensive ones. Caches and load
rules: ``docs/serving.md``.
"""

import concurrent.futures
import dataclasses
import threading
import time

from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.errors import Deadline, deadline_scope, MeshError, PlanningTimeout
from quadgrasp_core.grasping.candidates import evaluate
from quadgrasp_core.grasping.rejections import no_grasp_explanation, no_surface_explanation
from quadgrasp_core.grasping.rejections import success_message
from quadgrasp_core.grasping.selection import ranking
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.scene import Scene
from quadgrasp_core.serving.caches import Caches, Entry, MeshSource, succeeded
from quadgrasp_core.serving.context import request_deadline, request_plan
from quadgrasp_core.serving.database import GraspDatabase, serve_from_database
from quadgrasp_core.serving.memory import is_huge, MemoryRelease
from quadgrasp_core.serving.requests import Outcome, PlanOutcome, record_failure
from quadgrasp_core.serving.requests import RequestFailure
from quadgrasp_core.serving.workers import wait_result, Workers, WorkersBusy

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
# Seconds a BUSY answer tells the client to wait before calling again (timed-out plans free
# their threads within about 10 ms of their deadline, so the queue drains quickly).
BUSY_RETRY = 1.0
# A mesh may have at most this many vertices per allowed triangle (max_mesh_faces): a triangle
# soup has 3; more means unused vertices that would only cost conversion time.
MAX_VERTICES_PER_FACE = 3
# Seconds a plan may run past its request's deadline before the request gives up on it (the
# planner checks the deadline itself between candidates; this only covers a stage in flight).
PLAN_GRACE = 1.0


class GraspService:
    """
    Object and plan caches with their worker threads (see the module docstring).

    The constructor starts daemon threads and returns at once. ``shutdown`` stops them and
    makes waiting requests answer INTERNAL_ERROR ("shutting down") within ``workers.WAIT_SLICE``.
    ``on_prepare(label, n_faces, digest)``, when given, is called each time a mesh starts
    being prepared (the node logs it).
    """

    def __init__(self, on_prepare=None):
        self._on_prepare = on_prepare
        self._lock = threading.Lock()  # guards the caches and the topic mesh
        self._closing = threading.Event()
        self._caches = Caches()
        self._topic_mesh = None
        self._topic_error = None
        self._grasp_database = None
        self._memory = MemoryRelease()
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
        objects = self._caches.objects
        with self._lock:
            entry = objects.get(key)
            if entry is not None:
                future = entry.future
                failed = future.done() and future.exception() is not None and (
                    not isinstance(future.exception(), MeshError))
                if not failed:
                    objects.move_to_end(key)
                    return entry, future.done()
            held = self._caches.held_object(key)
            if held is not None:  # dropped from the objects, alive in a cached plan: reused
                entry = Entry(key, source.label, len(source.faces), concurrent.futures.Future())
                entry.future.set_result(held)
                objects[key] = entry
                self._caches.evict(settings)
                return entry, True
            entry = Entry(key, source.label, len(source.faces), None)
            try:
                entry.future = self._decomposers.submit(
                    self._prepare, entry, source, settings.decomposition, force=force)
            except WorkersBusy as exc:
                raise self._busy('decompositions', exc) from None
            objects[key] = entry
            self._caches.evict(settings)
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

    def cache_bytes(self):
        """Return the estimated bytes held by the caches (``Caches.cache_bytes``; a snapshot)."""
        return self._caches.cache_bytes()

    def cache_counts(self):
        """Return the entries of the caches: ``{'objects', 'aliases', 'plans', 'selections'}``."""
        with self._lock:
            return self._caches.counts()

    def shrink(self, settings):
        """Apply smaller cache sizes at once (after a parameter change)."""
        with self._lock:
            self._caches.evict(settings)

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
            entry = self._caches.objects.get(key)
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
                source = self._caches.aliases.get(object_id) if object_id else None
                if source is not None:
                    self._caches.aliases.move_to_end(object_id)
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
                self._caches.aliases[object_id] = source
                self._caches.aliases.move_to_end(object_id)
                self._caches.evict(settings)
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
        except Exception as exc:  # every failure becomes a code (requests.record_failure)
            record_failure(outcome, exc, 'send a larger timeout (or raise default_timeout); a '
                           'finished decomposition stays cached for the next call')
        outcome.time_total = time.perf_counter() - start
        if is_huge(request.n_faces, request.n_vertices):
            self._memory.soon()  # the message's memory back to the system (serving.memory)
        return outcome

    def _plan(self, request, settings, outcome, start):
        """Fill ``outcome`` for a request (raises what ``plan`` maps to codes)."""
        if request.vertices is not None:
            error = self.size_error(request.n_faces, request.n_vertices,
                                    settings.max_mesh_faces)
            if error:
                raise RequestFailure(Outcome.MESH_TOO_LARGE, error)
        gripper, params, context = request_plan(request, settings)
        timeout, deadline = request_deadline(request, settings)
        outcome.gripper, outcome.e_n_model = gripper, params.e_n_model
        if settings.grasp_database:
            with self._lock:
                topic = self._topic_mesh.digest if self._topic_mesh is not None else None
            if serve_from_database(self._database(settings.grasp_database), request,
                                   settings, gripper, params, outcome, topic_digest=topic,
                                   support=context.support):
                return

        source = self._source(request, settings)
        outcome.label, outcome.n_faces = source.label, len(source.faces)
        entry, hit = self._entry(source, settings)
        outcome.cache_hit = hit
        graspable = self._wait_for(
            entry.future, deadline,
            f'the decomposition of the {len(source.faces)}-face mesh took more than '
            f'{timeout:g} s', request.cancel)
        outcome.time_decomposition = 0.0 if hit else float(entry.seconds)
        scene = Scene.of(graspable, context.support, request.obstacles)
        key = (entry.key, gripper, params.candidate_key(), scene.support)
        plans = self._caches.plans
        with self._lock:
            job = plans.get(key)
            fresh = job is None or (job.done() and not succeeded(job))
            if fresh:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise PlanningTimeout(f'no time left for planning after the '
                                          f'decomposition (budget {timeout:g} s)')
                job = self._submit_plan(scene, gripper, params, deadline, timeout)
                if entry.key in self._caches.objects:  # not when its object was dropped
                    plans[key] = job
                    self._caches.evict(settings)
            else:
                plans.move_to_end(key)
            job.waiters += 1
        outcome.plan_cache_hit = not fresh and job.done()
        try:
            evaluated = self._wait_for(job, deadline + PLAN_GRACE,
                                       f'planning took more than {timeout:g} s', request.cancel)
        finally:
            self._leave(job)
        if request.on_candidates is not None:
            try:
                request.on_candidates(evaluated, gripper)
            except Exception:  # progress feedback only: never fails the plan
                pass
        result = self._select(key, evaluated, scene, gripper, params, deadline, timeout,
                              settings)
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

    def _select(self, key, evaluated, scene, gripper, params, deadline, timeout, settings):
        """Return the selection of a request's scene, cached by its mesh-frame parameters."""
        selection_key = (key, params, scene.obstacles)
        selections = self._caches.selections
        with self._lock:
            result = selections.get(selection_key)
            if result is not None:
                selections.move_to_end(selection_key)
                return result
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            raise PlanningTimeout(f'no time left to select grasps (budget {timeout:g} s)')
        result = ranking.select_grasps(evaluated, gripper, params, timeout=remaining,
                                       scene=scene)
        with self._lock:
            if key[0] in self._caches.objects:  # not when its object was dropped meanwhile
                selections[selection_key] = result
                self._caches.evict(settings)
        return result

    def _submit_plan(self, scene, gripper, params, deadline, timeout):
        """
        Return the future of a new plan job, with ``waiters`` and ``cancel`` (caller locks).

        The job goes to a planning thread; on an object with at most ``QUICK_REGIONS`` regions
        to the quick planner when no planning thread is idle. Raises ``RequestFailure`` BUSY
        when the queue it would join is full.
        """
        cancel = threading.Event()
        pool = self._planners
        if self._planners.idle == 0 and len(scene.graspable.regions) <= QUICK_REGIONS:
            pool = self._quick
        try:
            job = pool.submit(self._evaluate, scene, gripper, params, deadline, timeout, cancel)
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
            self._caches.drop_plan(job)

    @staticmethod
    def _busy(what, exc):
        """Return the BUSY failure of a full queue."""
        return RequestFailure(
            Outcome.BUSY,
            f'busy: {exc.queued} {what} already wait for the {exc.count} threads; nothing was '
            f'planned: call again in {BUSY_RETRY:g} s (requests on a cached object and plan '
            'are answered at once)')

    @staticmethod
    def _evaluate(scene, gripper, params, deadline, timeout, cancel):
        """Evaluate the candidates with the time left before the deadline (worker thread)."""
        remaining = deadline - time.monotonic()
        if remaining <= 0.0 or cancel.is_set():
            raise PlanningTimeout('the request waited for a free planner past its deadline')
        # The same deadline on perf_counter's clock, for the checks inside the stages.
        end = time.perf_counter() + remaining
        with deadline_scope(Deadline(end, cancel, timeout)):
            return evaluate.evaluate_candidates(scene, gripper, params=params,
                                                timeout=remaining)

    def _wait_for(self, future, deadline, what, cancel=None):
        """Return a future's result (``workers.wait_result``, this service's shutdown flag)."""
        return wait_result(future, deadline, what, self._closing, cancel)

    def shutdown(self):
        """Stop the worker threads; waiting requests answer at once."""
        self._closing.set()
        self._decomposers.shutdown()
        self._planners.shutdown()
        self._quick.shutdown()
