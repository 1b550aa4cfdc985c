"""
Quadric surface decomposition of a triangle mesh (Sec. IV of the paper).

``decompose(vertices, faces)`` cleans the mesh (:mod:`decomposition.meshes`), computes exact
per-face moments in the object's normalised frame (:mod:`decomposition.moments`), clusters
the faces greedily by quadric fit error (:mod:`quadgrasp_core.decomposition.clustering`), and fits,
classifies and brings to canonical form every region (:mod:`decomposition.surfaces`).
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core.decomposition.clustering import greedy_clustering, MergeTree
from quadgrasp_core.decomposition.meshes import clean_mesh, CleanMesh
from quadgrasp_core.decomposition.moments import clean_local_face_moments
from quadgrasp_core.decomposition.moments import clean_region_moments
from quadgrasp_core.decomposition.surfaces import fit_region, Region  # noqa: F401 (re-exported)
from quadgrasp_core.errors import check_deadline, ParameterError

# Regions fitted between two deadline checks of ``fit_regions`` (a fit takes about 0.1 ms).
FIT_DEADLINE_REGIONS = 64
# Faces whose moments are computed between two deadline checks (about 10 ms).
MOMENT_DEADLINE_FACES = 8192


@dataclasses.dataclass(frozen=True)
class DecompositionParams:
    """
    Thresholds of the decomposition, dimensionless (relative to the object's size).

    Attributes
    ----------
    fit_tolerance : float, in (0, 0.1]. Merging stops when the least merge cost exceeds it.
        A merge costs the larger of the RMS distances of its two parts to the union's fitted
        quadric (or plane), relative to the bounding-box diagonal: 0.004 lets a region
        deviate about 0.4 mm RMS from its quadric on a 10 cm object. Raise it for noisy
        scans, lower it to separate surfaces that meet smoothly.
    plane_tolerance : float, in (0, 0.1]. A region whose RMS distance to its best plane,
        relative to the diagonal, is at most this is a PLANE (the paper's plane exception).
    hierarchy_factor : float, in [1, 100]. The merge hierarchy is built up to
        ``fit_tolerance * hierarchy_factor`` so it can be cut again at any tolerance up to that
        without clustering again.
    plane_skip : float, in [0, plane_tolerance]. Speed shortcut: unions whose plane RMS
        distance is below it are costed as planes without solving for the quadric (the
        quadric could lower their cost by at most this). 0 disables it.
    exact_greedy : bool. True: Garland's exact greedy order (every cost of a merged cluster
        re-evaluated at once; O(n^1.5) on smooth uniform meshes, where one cluster grows
        with hundreds of neighbours). False (default): lazy re-evaluation with a refresh of
        all stale costs at a ladder of levels around the tolerance (see
        :mod:`quadgrasp_core.decomposition.clustering`).

    """

    fit_tolerance: float = 0.004
    plane_tolerance: float = 0.002
    hierarchy_factor: float = 4.0
    plane_skip: float = 0.0
    exact_greedy: bool = False

    def __post_init__(self):
        """Validate the ranges; raise ParameterError naming the offending field."""
        def check(name, lo, hi, lo_open):
            value = getattr(self, name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f'{name} must be a number, got {value!r}') from None
            bad = not math.isfinite(x) or x > hi or (x <= lo if lo_open else x < lo)
            if bad:
                bracket = '(' if lo_open else '['
                raise ParameterError(f'{name} must be in {bracket}{lo}, {hi}], got {value!r}')
            object.__setattr__(self, name, x)

        check('fit_tolerance', 0.0, 0.1, True)
        check('plane_tolerance', 0.0, 0.1, True)
        check('hierarchy_factor', 1.0, 100.0, False)
        check('plane_skip', 0.0, self.plane_tolerance, False)
        if not isinstance(self.exact_greedy, (bool, np.bool_)):
            raise ParameterError(f'exact_greedy must be a bool, got {self.exact_greedy!r}')

    @property
    def ceiling(self):
        """Return the tolerance up to which the hierarchy is built."""
        return self.fit_tolerance * self.hierarchy_factor


@dataclasses.dataclass(frozen=True, eq=False)
class Decomposition:
    """
    Result of :func:`decompose`.

    Attributes
    ----------
    mesh : CleanMesh, the cleaned mesh all indices refer to
    regions : list[Region], region i has id i
    face_labels : (m,) int64, region id of every face of ``mesh.faces``
    hierarchy : MergeTree, ``hierarchy.cut(tolerance)`` gives face labels at another
        tolerance (up to ``params.ceiling``); :meth:`recut` gives a whole Decomposition
    params : DecompositionParams
    timings : dict[str, float], seconds per stage (intake, moments, clustering, fitting,
        total)

    """

    mesh: CleanMesh
    regions: list
    face_labels: np.ndarray
    hierarchy: MergeTree
    params: DecompositionParams
    timings: dict

    def recut(self, fit_tolerance):
        """
        Return the decomposition at another fit tolerance, reusing the hierarchy.

        Raises ParameterError when ``fit_tolerance`` is out of the range of
        :class:`DecompositionParams` or above ``params.ceiling`` (decompose again with a larger
        ``hierarchy_factor`` then).
        """
        t0 = time.perf_counter()
        # validates fit_tolerance (a number in (0, 0.1]) before it is divided by
        params = dataclasses.replace(self.params, fit_tolerance=fit_tolerance,
                                     hierarchy_factor=1.0)
        labels = self.hierarchy.cut(params.fit_tolerance)
        factor = min(100.0, max(1.0, self.params.ceiling / params.fit_tolerance))
        params = dataclasses.replace(params, hierarchy_factor=factor)
        t1 = time.perf_counter()
        regions = fit_regions(self.mesh, labels, params)
        t2 = time.perf_counter()
        timings = {'clustering': t1 - t0, 'fitting': t2 - t1, 'total': t2 - t0}
        return Decomposition(mesh=self.mesh, regions=regions, face_labels=labels,
                             hierarchy=self.hierarchy, params=params, timings=timings)


def normalised_frame(mesh):
    """Return (origin (3,) m, scale m) of the normalised frame (centred, unit diagonal)."""
    lo, hi = mesh.bounds
    return 0.5 * (lo + hi), mesh.scale


def fit_regions(mesh, labels, params, deadline=None):
    """
    Fit and classify every region of a labelling.

    Parameters
    ----------
    mesh
        CleanMesh
    labels
        (m,) int64, region id per face, ids 0..R-1
    params
        DecompositionParams
    deadline
        None (the thread's ambient deadline, if any), absolute ``time.perf_counter()``
        seconds or an object with ``check(stage)``: checked every ``FIT_DEADLINE_REGIONS``
        regions (``PlanningTimeout``)

    Returns
    -------
    list[Region], region i has id i. Each region is fitted in its own centred frame scaled
    to its RMS radius, for conditioning.

    """
    labels = np.asarray(labels, dtype=np.int64)
    n_regions = int(labels.max()) + 1
    areas = mesh.face_areas
    corners = mesh.vertices[mesh.faces]
    # (m, 3) face centroids, metres: the same sums as corners.mean(axis=1), without its
    # strided reduction
    cent = (corners[:, 0] + corners[:, 1] + corners[:, 2]) / 3.0
    region_area = np.bincount(labels, weights=areas, minlength=n_regions)
    origins = np.stack([np.bincount(labels, weights=areas * cent[:, d], minlength=n_regions)
                        for d in range(3)], axis=1) / region_area[:, None]
    # RMS radius about the centroid, from face vertices (never zero for a real triangle)
    d2 = ((corners - origins[labels][:, None, :]) ** 2).sum(axis=2).mean(1)
    scales = np.sqrt(np.bincount(labels, weights=areas * d2, minlength=n_regions)
                     / region_area)
    scales = np.maximum(scales, 1e-12 * mesh.scale)
    moms = clean_region_moments(mesh, labels, origins, scales)
    order = np.argsort(labels, kind='stable')
    bounds = np.searchsorted(labels[order], np.arange(n_regions + 1))
    regions = []
    for r in range(n_regions):
        if r % FIT_DEADLINE_REGIONS == 0:
            check_deadline(deadline, 'fitting the regions')
        fi = order[bounds[r]:bounds[r + 1]]
        regions.append(fit_region(r, mesh, fi, moms[r], origins[r], scales[r],
                                  params.fit_tolerance, params.plane_tolerance,
                                  face_centroids=cent[fi]))
    return regions


def _face_moments_in_time(mesh, origin, scale, deadline):
    """
    Return ``clean_local_face_moments`` computed in slices, checking the deadline between them.

    Returns (moments (m, 35) float64, centroids (m, 3) float64), each face's about its centroid.
    """
    m = len(mesh.faces)
    moments = np.empty((m, 35))
    centroids = np.empty((m, 3))
    for lo in range(0, m, MOMENT_DEADLINE_FACES):
        check_deadline(deadline, 'computing the face moments')
        hi = min(m, lo + MOMENT_DEADLINE_FACES)
        part = dataclasses.replace(mesh, faces=mesh.faces[lo:hi])
        moments[lo:hi], centroids[lo:hi] = clean_local_face_moments(part, origin, scale)
    return moments, centroids


def decompose(vertices, faces, params=None, all_vertices_finite=False, deadline=None):
    """
    Decompose a triangle mesh into quadric surface regions.

    Parameters
    ----------
    vertices, faces, all_vertices_finite
        The mesh ((n, 3) float64 metres, (m, 3) integer vertex indices) and the rule for
        unused vertices, as for :func:`quadgrasp_core.decomposition.meshes.clean_mesh`.
    params
        DecompositionParams or None (defaults)
    deadline
        None (default: no limit, unless the thread has an ambient deadline, see
        ``errors.deadline_scope``), absolute ``time.perf_counter()`` seconds, or an object
        with ``check(stage)`` (and ``end``): checked between the stages, inside the
        clustering loop and between region fits. A topic mesh is not tied to a request and
        is decomposed without one.

    Returns
    -------
    Decomposition

    Raises
    ------
    MeshError
        The mesh is unusable (see :func:`quadgrasp_core.decomposition.meshes.clean_mesh`).
    ParameterError
        ``params`` is not a DecompositionParams.
    PlanningTimeout
        The deadline passed.

    """
    if params is None:
        params = DecompositionParams()
    if not isinstance(params, DecompositionParams):
        raise ParameterError(f'params must be a DecompositionParams, got {type(params).__name__}')
    t0 = time.perf_counter()
    mesh = clean_mesh(vertices, faces, all_vertices_finite, deadline)
    t1 = time.perf_counter()
    origin, scale = normalised_frame(mesh)
    fm, centroids = _face_moments_in_time(mesh, origin, scale, deadline)
    t2 = time.perf_counter()
    tree = greedy_clustering(fm, mesh.face_adjacency, params.ceiling, centroids=centroids,
                             plane_skip=params.plane_skip, overwrite=True,
                             lazy=not params.exact_greedy, sweep_at=params.fit_tolerance,
                             face_normals=mesh.face_normals * mesh.face_areas[:, None],
                             deadline=deadline)
    del fm
    labels = tree.cut(params.fit_tolerance)
    t3 = time.perf_counter()
    regions = fit_regions(mesh, labels, params, deadline)
    t4 = time.perf_counter()
    timings = {'intake': t1 - t0, 'moments': t2 - t1, 'clustering': t3 - t2,
               'fitting': t4 - t3, 'total': t4 - t0}
    return Decomposition(mesh=mesh, regions=regions, face_labels=labels, hierarchy=tree,
                         params=params, timings=timings)
