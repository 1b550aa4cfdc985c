"""
The service's caches: prepared objects, aliases, plans and selections, bounded by count and bytes.

``Caches`` holds four least recently used maps, keyed by content, never by object identity:

- ``objects``: ``(source digest, decomposition key)`` to an ``Entry`` (the future of the
  ``objects.GraspableObject``);
- ``aliases``: ``object_id`` to the ``MeshSource`` it names;
- ``plans``: ``(object key, gripper, candidate fields, support plane)`` to the future of the
  evaluated candidates;
- ``selections``: ``(plan key, PlanParams, obstacles)`` to the selected ``PlanResult``.

Bounds (``evict``): the counts of the settings, then ``cache_megabytes`` of the estimate
``cache_bytes`` (``OBJECT_BYTES_PER_FACE`` per triangle of every object alive in them,
``GRASP_BYTES`` plus the wrenches per cached grasp). Nothing here locks: the caller holds its
lock around every call.
"""

import collections
import concurrent.futures
import dataclasses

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


def succeeded(future):
    """Return True when ``future`` finished with a result (not cancelled, no exception)."""
    return future.done() and not future.cancelled() and future.exception() is None


def grasps_bytes(grasps):
    """Return the estimated bytes of cached grasps (``GRASP_BYTES`` plus their wrenches)."""
    return sum(GRASP_BYTES + getattr(getattr(g, 'wrenches', None), 'nbytes', 0) for g in grasps)


@dataclasses.dataclass
class Entry:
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


class Caches:
    """The four caches of ``GraspService`` (see the module docstring; the caller locks)."""

    def __init__(self):
        self.objects = collections.OrderedDict()
        self.aliases = collections.OrderedDict()
        self.plans = collections.OrderedDict()
        self.selections = collections.OrderedDict()

    def held_object(self, key):
        """Return the object of ``key`` held by a cached plan or selection, or None."""
        for plan_key, job in reversed(self.plans.items()):
            if plan_key[0] == key and succeeded(job):
                return job.result().graspable
        for selection_key, result in reversed(self.selections.items()):
            if selection_key[0][0] == key:
                return result.graspable
        return None

    def evict(self, settings):
        """
        Drop least recently used entries beyond the cache bounds.

        Counts first (objects, aliases, plans, selections: a plan may outlive its object's
        entry, and the object is then reused from it); then bytes: plans and selections whose
        object has no entry go first, then the least recently used objects with their plans
        and selections, until ``cache_bytes`` is within ``cache_megabytes`` (the newest
        object is always kept).
        """
        for cache in (self.objects, self.aliases):
            while len(cache) > settings.cache_size:
                cache.popitem(last=False)
        for cache in (self.plans, self.selections):
            while len(cache) > settings.plan_cache_size:
                cache.popitem(last=False)
        budget = settings.cache_megabytes * 1e6
        while self.cache_bytes() > budget:
            orphans = ([k for k in self.plans if k[0] not in self.objects]
                       + [k for k in self.selections if k[0][0] not in self.objects])
            if orphans:
                for key in orphans:
                    self.plans.pop(key, None)
                    self.selections.pop(key, None)
            elif len(self.objects) > 1:
                self.drop_object(next(iter(self.objects)))
            elif len(self.selections) > 1:
                self.selections.popitem(last=False)
            elif len(self.plans) > 1:
                self.plans.popitem(last=False)
            else:
                break  # the newest object alone is over the budget: it is kept

    def drop_object(self, key):
        """Drop an object and the plans and selections made on it."""
        self.objects.pop(key, None)
        for plan_key in [k for k in self.plans if k[0] == key]:
            del self.plans[plan_key]
        for selection_key in [k for k in self.selections if k[0][0] == key]:
            del self.selections[selection_key]

    def drop_plan(self, job):
        """Drop every plan entry of the future ``job``."""
        for key, other in list(self.plans.items()):
            if other is job:
                del self.plans[key]

    def cache_bytes(self):
        """
        Return the estimated bytes held by the caches (objects, plans, selections).

        Every object alive in them counts once, ``OBJECT_BYTES_PER_FACE`` per triangle (one
        being prepared by its mesh's triangles, a failed one nothing); plans and selections
        ``GRASP_BYTES`` plus the wrench array per grasp and ``VERDICT_BYTES`` per verdict.
        """
        total = 0
        objects = {}
        for entry in self.objects.values():
            future = entry.future
            if not future.done():
                total += OBJECT_BYTES_PER_FACE * entry.n_faces
            elif succeeded(future):
                objects[id(future.result())] = future.result()
        for job in self.plans.values():
            if succeeded(job):
                result = job.result()
                objects[id(result.graspable)] = result.graspable
                total += grasps_bytes(result.candidates) + VERDICT_BYTES * len(result.verdicts)
        for result in self.selections.values():
            objects[id(result.graspable)] = result.graspable
            total += grasps_bytes(result.grasps)
        return total + sum(OBJECT_BYTES_PER_FACE * len(graspable.mesh.faces)
                           for graspable in objects.values() if graspable is not None)

    def counts(self):
        """Return the entries of the caches: ``{'objects', 'aliases', 'plans', 'selections'}``."""
        return {'objects': len(self.objects), 'aliases': len(self.aliases),
                'plans': len(self.plans), 'selections': len(self.selections)}
