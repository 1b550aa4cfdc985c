"""
Grasp planning entry point: decomposition, postures, collision, contact, quality, ranking.

``plan_grasps`` runs the whole pipeline of the paper (Sec. IV-VI) on one mesh:

1. Decompose the mesh into quadric regions (``decomposition.decompose``), or reuse a given
   decomposition (its cleaned mesh is then the object).
2. Graspable regions: ellipsoids and elliptic cylinders that are convex (the paper), plus planes
   (an extension, see ``postures.py``), of the requested types, whose median largest principal
   curvature over the region's faces is at most ``max_curvature`` (Sec. V: "surfaces curved
   more than a threshold are skipped"). When planes are requested, regions of other types
   whose normals are coherent (``postures.patch_frame``) are planned on with plane postures
   (a scanned box face that the decomposition fitted with a nearly flat quadric); their
   grasps report the region's own type. When ellipsoids are requested, convex two-sheet
   hyperboloid and elliptic paraboloid regions that are not coherent enough for that get the
   plane postures in the frame tangent to their quadric at their centroid, where both
   principal curvatures are positive and at most ``max_curvature``
   (``postures.local_ellipsoid_frame``, an extension beyond the paper). When elliptic
   cylinders are requested, convex one-sheet hyperboloid regions that a pad sees as a
   cylinder (axial sag over half the pad width at most the indentation depth) get the 24
   cylinder postures about their axis (``postures.near_cylinder_frame``, an extension).
3. Candidate postures per region (``postures.py``: 24 per ellipsoid and per cylinder, plus up
   to 8 patch postures when the region's normals are coherent; up to 8 per plane and per
   local-ellipsoid region; 24 per near-cylinder region).
4. Each candidate is checked in this order; the first failing check counts its rejection:

   - ``rejected_opening``: the quadric's opening (twice the semi-axis along the closing axis)
     exceeds ``max_opening``; then, after closing the pads on the mesh (``collision.py``), the
     touch width exceeds ``max_opening`` or the width pressed by the indentation on both sides
     is below ``min_opening``.
   - ``rejected_off_surface``: a pad's closing line misses the object, or its centre lands on
     a face of another region than the target (for planes: the pad on the plane).
   - ``rejected_collision``: a pad first touches another region than the target, and its
     centre only more than the indentation depth later (a bottle's shoulder beside a neck
     shorter than the pad is wide), or a finger (with the volume it sweeps while closing) or
     the palm (with its approach corridor) meets the mesh (python-fcl; geometry within the
     indentation depth of a pad face is the pad's intended soft contact, not a collision).
   - ``rejected_curvature``: the target's largest principal curvature at a pad's contact
     exceeds ``max_curvature`` (Sec. V: "target sharper than a threshold").
   - ``rejected_quality``: a pad has no contact patch, or the epsilon of the grasp is zero
     (not force closure) or below ``min_quality``.

5. Contact patches of both pads pressed ``indentation_depth`` into the surface (``contact.py``:
   from the mesh by default, or analytically from the region's quadric), soft-finger wrench
   sets (``wrenches.py``) and the Ferrari-Canny epsilon (``quality.py``, L1 and L-infinity).
6. Ranking by the chosen metric, descending; ties by (surface_id, candidate index). Ranks
   are 1-based (1 = best). Qualities are compared after quantising them in steps of
   ``tolerances.QUALITY_TIE_RELATIVE`` (1e-9) of the best quality (``ranking_key``), so
   grasps whose qualities agree up to round-off (symmetric twins) tie and keep the same order
   under a change of units or a rigid motion of the object.

Torque normalisation (``PlanResult.torque_scale``): torques are taken about the object's centre
of mass (the volume centroid of a closed mesh, else the area centroid of its surface) and
divided by the largest distance from that point to a vertex: GraspIt's convention. For a box
this equals half its bounding-box diagonal; unlike an axis-aligned box it does not change when
the object is rotated, so the qualities are invariant under rigid motions of the object.

Everything is deterministic: same input, same output.
"""

import collections
import dataclasses
import math
import threading
import time
import weakref

import numpy as np
from quadgrasp_core import contact as contact_module
from quadgrasp_core import quality as quality_module
from quadgrasp_core import tolerances
from quadgrasp_core.collision import ObjectGeometry
from quadgrasp_core.decomposition import decompose, DecompositionParams
from quadgrasp_core.errors import ParameterError, PlanningTimeout
from quadgrasp_core.gripper import DEFAULT_GRIPPER, Gripper, load_gripper
from quadgrasp_core.postures import (
    CylinderFrame, flat_postures, GRASPABLE_TYPES, local_ellipsoid_frame, near_cylinder_frame,
    near_cylinder_postures, PATCH_FIRST_INDEX, patch_frame, postures_for_region)
from quadgrasp_core.surfaces import principal_curvatures_at, SurfaceType
from quadgrasp_core.wrenches import contact_slices, soft_finger_wrenches, wrenches_per_contact
from scipy.spatial.transform import Rotation

#: Keys of ``PlanResult.counts`` (the design's names plus ``feasible``).
COUNT_KEYS = ('surfaces_found', 'surfaces_graspable', 'candidates_generated', 'rejected_opening',
              'rejected_collision', 'rejected_off_surface', 'rejected_curvature',
              'rejected_quality', 'feasible')
#: Keys of ``PlanResult.timings`` (seconds).
TIMING_KEYS = ('decomposition', 'postures', 'quality', 'total')

# Faces sampled per region (evenly over its face list) for the region-level curvature test.
REGION_CURVATURE_SAMPLES = 64
# A vertex set whose signed volume is below this fraction of scale^3 has no usable volume
# centroid (open surface); the area centroid is used instead.
VOLUME_RELATIVE_MIN = 1e-9

# Cleaned meshes whose fcl BVH and ray intersectors are kept for reuse (see _mesh_tools).
MESH_TOOLS_CACHE = 4

_METRICS = {'l1': 'epsilon_l1', 'linf': 'epsilon_linf'}
_METRICS_OTHER = {'l1': 'linf', 'linf': 'l1'}


@dataclasses.dataclass(frozen=True)
class PlanParams:
    """
    Parameters of ``plan_grasps`` (validated on creation; ``ParameterError`` when bad).

    Attributes
    ----------
    max_grasps : int
        Largest number of grasps returned (>= 1).
    min_quality : float
        Smallest quality (epsilon, >= 0) of a returned grasp; 0.0: only force closure needed.
    surface_types : frozenset of SurfaceType or None
        Region types to plan on; None: all of ``postures.GRASPABLE_TYPES``.
    max_curvature : float, 1/m
        Curvature threshold of regions and contacts (200 1/m: radius 5 mm).
    metric : str
        ``'l1'`` or ``'linf'``: the epsilon used for ranking (both are reported).
    contact_model : str
        ``'mesh'`` (sample the actual mesh under the pad) or ``'analytic'`` (from the quadric
        of the region under the pad centre). With ``'analytic'``, a pad whose centre lands on
        a region without a closed form (a type other than plane, ellipsoid and elliptic
        cylinder, or a non-convex one: the opposite pad of a plane posture, patch postures on
        other types) gets the mesh model instead; its patch says so (``method = 'mesh'``).
    e_n_model : str
        ``'stress'`` (e_n of the Winkler stress, the paper) or ``'ciocarlie'`` (8/15 sqrt(ab),
        the baseline).
    friction_edges : int
        Edges of the linearised friction ellipsoid per contact (>= 3), see ``wrenches.py``.
    decomposition : DecompositionParams or None
        Parameters of the decomposition; None: its defaults.

    """

    max_grasps: int = 10
    min_quality: float = 0.0
    surface_types: object = None
    max_curvature: float = 200.0
    metric: str = 'l1'
    contact_model: str = 'mesh'
    e_n_model: str = 'stress'
    friction_edges: int = 8
    decomposition: object = None

    def __post_init__(self):
        """Validate every field and normalise ``surface_types`` to a frozenset."""
        if (isinstance(self.max_grasps, bool) or not isinstance(self.max_grasps, (int, np.integer))
                or self.max_grasps < 1):
            raise ParameterError(f'max_grasps must be an integer >= 1, got {self.max_grasps!r}')
        object.__setattr__(self, 'max_grasps', int(self.max_grasps))
        if not _finite_number(self.min_quality) or self.min_quality < 0.0:
            raise ParameterError(f'min_quality must be a finite number >= 0, got '
                                 f'{self.min_quality!r}')
        if not _finite_number(self.max_curvature) or self.max_curvature <= 0.0:
            raise ParameterError(f'max_curvature must be a finite number > 0 (1/m), got '
                                 f'{self.max_curvature!r}')
        if self.metric not in _METRICS:
            raise ParameterError(f'metric must be one of {sorted(_METRICS)}, got {self.metric!r}')
        if self.contact_model not in ('mesh', 'analytic'):
            raise ParameterError(f"contact_model must be 'mesh' or 'analytic', got "
                                 f'{self.contact_model!r}')
        if self.e_n_model not in ('stress', 'ciocarlie'):
            raise ParameterError(f"e_n_model must be 'stress' or 'ciocarlie', got "
                                 f'{self.e_n_model!r}')
        if (isinstance(self.friction_edges, bool)
                or not isinstance(self.friction_edges, (int, np.integer))
                or not 3 <= self.friction_edges <= 32):
            raise ParameterError(f'friction_edges must be an integer in [3, 32], got '
                                 f'{self.friction_edges!r}')
        object.__setattr__(self, 'friction_edges', int(self.friction_edges))
        if self.surface_types is not None:
            try:
                types = frozenset(SurfaceType(int(t)) for t in self.surface_types)
            except (TypeError, ValueError) as error:
                raise ParameterError(f'surface_types must be SurfaceType values, got '
                                     f'{self.surface_types!r}') from error
            object.__setattr__(self, 'surface_types', types)
        if self.decomposition is not None and not isinstance(self.decomposition,
                                                             DecompositionParams):
            raise ParameterError('decomposition must be a DecompositionParams or None')


@dataclasses.dataclass(frozen=True)
class Grasp:
    """
    One ranked grasp (SI units, mesh frame).

    Attributes
    ----------
    rank : int
        1 for the best grasp, then 2, 3, ... (the order of ``PlanResult.grasps``).
    position : (3,) float64, metres
        Gripper frame origin: midway between the pad centres at first touch.
    rotation : (3, 3) float64
        Columns: gripper x, y (closing), z (approach) in the mesh frame.
    quality : float
        The ranking metric's epsilon (dimensionless).
    quality_l1, quality_linf : float (properties)
        Both epsilon variants; the one not used for ranking is computed on first access.
    opening_width : float, metres
        Distance between the pad faces when both first touch (before pressing).
    surface_id : int
        Target region id.
    surface_type : SurfaceType
        Target region type.
    contacts : tuple of two contact.ContactPatch
        Pad at -y first.
    candidate_index : int
        Index of the posture within its region (``postures.py``).
    wrenches : (w, 6) float64
        The grasp's linearised wrench set (unit normal forces, torques / torque_scale).
    slices : tuple of slice
        Rows of ``wrenches`` per contact (pad at -y first).

    """

    rank: int
    position: np.ndarray
    rotation: np.ndarray
    quality: float
    opening_width: float
    surface_id: int
    surface_type: SurfaceType
    contacts: tuple
    candidate_index: int = 0
    wrenches: np.ndarray = dataclasses.field(default=None, repr=False, compare=False)
    slices: tuple = dataclasses.field(default=(), repr=False, compare=False)
    metric: str = 'l1'

    @property
    def quality_l1(self):
        """Return the L1 epsilon (computed on first access unless it ranked the grasps)."""
        return self._epsilon('l1')

    @property
    def quality_linf(self):
        """Return the L-infinity epsilon (computed on first access unless it ranked)."""
        return self._epsilon('linf')

    def _epsilon(self, name):
        if name == self.metric:
            return self.quality
        # The L-infinity hull of the Minkowski sum costs about 30 times the L1 hull: only
        # evaluated for the grasps whose value is asked for, then cached on the instance.
        cache = self.__dict__.setdefault('_epsilon_cache', {})
        if name not in cache:
            metric = getattr(quality_module, _METRICS[name])
            cache[name] = float(metric(self.wrenches, self.slices))
        return cache[name]

    @property
    def quaternion_xyzw(self):
        """Return the orientation as a unit quaternion (x, y, z, w), w >= 0."""
        quat = Rotation.from_matrix(self.rotation).as_quat()
        if quat[3] < 0.0:
            quat = -quat
        return quat


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """
    Result of ``plan_grasps``.

    Attributes
    ----------
    grasps : list of Grasp
        Best first, at most ``max_grasps``.
    decomposition : decomposition.Decomposition
        The decomposition planned on (computed or passed in).
    counts : dict of str to int
        ``COUNT_KEYS``; ``feasible`` counts grasps that passed every check (before the
        ``max_grasps`` cut).
    timings : dict of str to float
        ``TIMING_KEYS``, seconds; ``decomposition`` is 0.0 when one was passed in.
    torque_scale : float, metres
        Length the torques were divided by (see the module docstring).
    torque_reference : (3,) float64, metres
        Point the torques were taken about.
    verdicts : dict of (int, int) to str
        For every candidate, keyed by (surface_id, candidate index): the count that rejected it
        (``'rejected_opening'``, ...) or ``'feasible'``.

    """

    grasps: list
    decomposition: object
    counts: dict
    timings: dict
    torque_scale: float
    torque_reference: np.ndarray
    verdicts: dict = dataclasses.field(default_factory=dict)


def _finite_number(value):
    return (not isinstance(value, bool) and isinstance(value, (int, float, np.floating))
            and math.isfinite(value))


def torque_reference_and_scale(mesh):
    """
    Return the torque reference point (3,) metres and the torque scale, metres, of a mesh.

    ``mesh`` has ``vertices (n, 3)``, ``faces (m, 3)`` and ``face_areas (m,)``. The reference
    is the volume centroid when the mesh encloses a volume, else the area centroid; the scale
    is the largest distance from it to a vertex.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    tri = vertices[faces]
    # Centre first, so the signed volumes do not cancel badly for objects far from the origin.
    shift = vertices.mean(axis=0)
    tri = tri - shift
    volumes = np.einsum('ij,ij->i', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    volume = volumes.sum()
    scale = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    report = getattr(mesh, 'report', None)
    closed = report is None or getattr(report, 'boundary_edges', 0) == 0
    if closed and volume > VOLUME_RELATIVE_MIN * scale ** 3:
        reference = (volumes[:, None] * tri.sum(axis=1)).sum(axis=0) / (4.0 * volume)
    else:
        areas = np.asarray(mesh.face_areas, dtype=np.float64)
        reference = (areas[:, None] * tri.mean(axis=1)).sum(axis=0) / areas.sum()
    reference = reference + shift
    radius = float(np.max(np.linalg.norm(vertices - reference, axis=1)))
    return reference, radius


class _Deadline:
    def __init__(self, start, timeout):
        if timeout is None:
            self.end = math.inf
        else:
            if not _finite_number(timeout) or timeout <= 0.0:
                raise ParameterError(f'timeout must be a finite number of seconds > 0 or None, '
                                     f'got {timeout!r}')
            self.end = start + float(timeout)
        self.timeout = timeout

    def check(self, stage):
        if time.perf_counter() > self.end:
            raise PlanningTimeout(
                f'planning ran out of its {self.timeout:g} s budget during {stage}; give a '
                'longer timeout, a smaller mesh, or fewer surface types')


def _region_curvature(mesh, region):
    """Return the median largest principal curvature over sampled faces of a region, 1/m."""
    faces = np.asarray(region.face_indices, dtype=np.int64)
    if len(faces) == 0:
        return math.inf
    step = max(1, len(faces) // REGION_CURVATURE_SAMPLES)
    faces = faces[::step]
    points = mesh.vertices[mesh.faces[faces]].mean(axis=1)
    k1 = np.asarray(principal_curvatures_at(region, points)[0], dtype=np.float64)
    k1 = k1[np.isfinite(k1)]
    if len(k1) == 0:
        return math.inf
    return float(np.median(k1))


def _graspable(decomposition, params, gripper):
    """Return ``[(region, plane_frame_or_None)]`` of the regions postures are made for."""
    allowed = GRASPABLE_TYPES if params.surface_types is None else (
        GRASPABLE_TYPES & params.surface_types)
    selected = []
    for region in decomposition.regions:
        surface_type = SurfaceType(int(region.surface_type))
        if surface_type not in GRASPABLE_TYPES:
            frame = None
            if SurfaceType.PLANE in allowed:
                frame = patch_frame(decomposition.mesh, region)
            if frame is None and SurfaceType.ELLIPSOID in allowed:
                frame = local_ellipsoid_frame(decomposition.mesh, region, params.max_curvature)
            if (frame is None and SurfaceType.ELLIPTIC_CYLINDER in allowed
                    and _region_curvature(decomposition.mesh, region) <= params.max_curvature):
                frame = near_cylinder_frame(decomposition.mesh, region, gripper)
            if frame is not None:
                selected.append((region, frame))
            continue
        if surface_type not in allowed:
            continue
        frame = None
        if surface_type != SurfaceType.PLANE:
            if not bool(region.convex):
                continue
            if _region_curvature(decomposition.mesh, region) > params.max_curvature:
                continue
            frame = patch_frame(decomposition.mesh, region)
        selected.append((region, frame))
    return selected


def graspable_regions(decomposition, params=None, gripper=None):
    """
    Return the regions of a decomposition that postures are generated for, in id order.

    Ellipsoids and elliptic cylinders that are convex, and planes, of ``params.surface_types``,
    whose median largest principal curvature over the region is at most
    ``params.max_curvature`` (planes are flat and always pass); and, of the other types: when
    planes are allowed, regions whose normals are coherent (``postures.patch_frame``); when
    ellipsoids are allowed, convex two-sheet hyperboloids and elliptic paraboloids that are
    locally convex at their centroid (``postures.local_ellipsoid_frame``); when cylinders are
    allowed, convex one-sheet hyperboloids that the gripper's pad sees as cylinders
    (``postures.near_cylinder_frame``, which needs ``gripper``: None takes the default
    gripper, ``gripper.DEFAULT_GRIPPER``).
    """
    params = PlanParams() if params is None else params
    if gripper is None:
        gripper = load_gripper(DEFAULT_GRIPPER)
    return [region for region, _ in _graspable(decomposition, params, gripper)]


def _d2_limits(region, point, d2):
    """Return where a cylinder region ends along ``d2`` from ``point`` (lo < 0 < hi) or None."""
    if SurfaceType(int(region.surface_type)) != SurfaceType.ELLIPTIC_CYLINDER:
        return None
    if not math.isfinite(float(region.length)) or float(region.length) <= 0.0:
        return None
    axis = np.asarray(region.rotation, dtype=np.float64)[:, 2]
    ends = np.asarray(region.center, dtype=np.float64) + np.outer(
        [-0.5 * region.length, 0.5 * region.length], axis)
    along = (ends - point) @ d2
    lo, hi = float(along.min()), float(along.max())
    if not lo < 0.0 < hi:
        return None
    return (lo, hi)


class _MeshTools:
    """The ray and collision structures of one cleaned mesh, built on first use."""

    def __init__(self, mesh):
        self._mesh = weakref.ref(mesh)
        self._vertices = mesh.vertices
        self._faces = mesh.faces
        self._geometry = None
        self._contact = None
        self._lock = threading.Lock()

    def alive(self, mesh):
        return self._mesh() is mesh

    def geometry(self):
        # One ray intersector (embree scene) for the pad closing and the mesh contact model.
        contact = self.mesh_contact()
        with self._lock:
            if self._geometry is None:
                self._geometry = ObjectGeometry(self._vertices, self._faces,
                                                ray_intersector=contact.intersector)
            return self._geometry

    def mesh_contact(self):
        with self._lock:
            if self._contact is None:
                self._contact = contact_module.MeshContact(self._vertices, self._faces)
            return self._contact


_TOOLS = collections.OrderedDict()
_TOOLS_LOCK = threading.Lock()


def _mesh_tools(mesh):
    """
    Return the cached ``_MeshTools`` of a cleaned mesh (the same object, not equal content).

    Keeps ``MESH_TOOLS_CACHE`` meshes, so planning again on a cached decomposition (the node's
    cache) does not rebuild the fcl BVH and the ray intersectors. Results do not depend on it.
    """
    key = id(mesh)
    with _TOOLS_LOCK:
        tools = _TOOLS.get(key)
        if tools is None or not tools.alive(mesh):
            tools = _MeshTools(mesh)
            _TOOLS[key] = tools
        _TOOLS.move_to_end(key)
        while len(_TOOLS) > MESH_TOOLS_CACHE:
            _TOOLS.popitem(last=False)
        return tools


class _ContactModel:
    """Contact patches of both pads of feasible candidates, mesh-based or analytic."""

    def __init__(self, decomposition, gripper, params):
        self.mesh = decomposition.mesh
        self.regions = decomposition.regions
        self.labels = np.asarray(decomposition.face_labels, dtype=np.int64)
        self.gripper = gripper
        self.params = params
        self.pad_size = (gripper.pad_width, gripper.pad_length)
        self._mesh_contact = None

    def _mesh(self):
        if self._mesh_contact is None:
            self._mesh_contact = _mesh_tools(self.mesh).mesh_contact()
        return self._mesh_contact

    def _mesh_patches(self, centres, normals, xs):
        return self._mesh().patches(
            centres, normals, xs, self.pad_size, self.gripper.indentation_depth,
            self.gripper.pad_stiffness)

    def patches(self, centres, normals, xs, points, faces):
        """
        Return one ContactPatch per pad.

        ``centres``, ``normals`` (into the object), ``xs``: (k, 3) pad face centres at first
        touch, metres; ``points`` (k, 3) metres where the pad centre rays hit the mesh (on the
        quadric's principal axis for the paper's postures: its tangent point); ``faces`` (k,)
        the faces hit there.
        """
        if self.params.contact_model == 'mesh':
            return self._mesh_patches(centres, normals, xs)
        result = [None] * len(centres)
        fallback = []
        for i in range(len(centres)):
            region = self.regions[int(self.labels[faces[i]])]
            surface_type = SurfaceType(int(region.surface_type))
            if surface_type not in GRASPABLE_TYPES or (
                    surface_type != SurfaceType.PLANE and not bool(region.convex)):
                fallback.append(i)
                continue
            k1, k2, d1, d2 = principal_curvatures_at(region, points[i][None])
            k1, k2 = float(np.ravel(k1)[0]), float(np.ravel(k2)[0])
            d1, d2 = np.asarray(d1).reshape(3), np.asarray(d2).reshape(3)
            if surface_type == SurfaceType.PLANE:
                k1 = k2 = 0.0
            if not (math.isfinite(k1) and math.isfinite(k2)) or k2 < 0.0:
                fallback.append(i)
                continue
            try:
                result[i] = contact_module.analytic_patch(
                    k1, k2, d1, d2, points[i], normals[i], centres[i], xs[i], self.pad_size,
                    self.gripper.indentation_depth, self.gripper.pad_stiffness,
                    d2_limits=_d2_limits(region, points[i], d2))
            except ParameterError:
                # The quadric's local frame does not suit the closed forms here (a direction
                # along the pad normal, say): integrate the mesh instead.
                fallback.append(i)
        if fallback:
            meshed = self._mesh_patches(centres[fallback], normals[fallback], xs[fallback])
            for i, patch in zip(fallback, meshed):
                result[i] = patch
        return result


def _check_inputs(gripper, params):
    if not isinstance(gripper, Gripper):
        raise ParameterError(f'gripper must be a gripper.Gripper, got {type(gripper).__name__}')
    if params is None:
        params = PlanParams()
    if not isinstance(params, PlanParams):
        raise ParameterError(f'params must be a PlanParams or None, got {type(params).__name__}')
    return params


def plan_grasps(vertices, faces, gripper, params=None, decomposition=None, timeout=None):
    """
    Plan parallel-gripper grasps on a triangle mesh (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Mesh vertices; ignored when ``decomposition`` is given (its cleaned mesh is used).
    faces : (m, 3) integer
        Triangles, indices into ``vertices``; ignored when ``decomposition`` is given.
    gripper : gripper.Gripper
        The gripper (apply request overrides with ``Gripper.with_overrides`` first).
    params : PlanParams, optional
        Planning parameters; default ``PlanParams()``.
    decomposition : decomposition.Decomposition, optional
        A decomposition of this mesh to reuse (a cache); None: decompose here.
    timeout : float, seconds, optional
        Time budget; ``PlanningTimeout`` is raised when it runs out. None: no limit.

    Returns
    -------
    PlanResult

    Raises
    ------
    MeshError
        The mesh is unusable (from the decomposition).
    ParameterError
        A parameter is out of range.
    PlanningTimeout
        The time budget ran out.

    """
    start = time.perf_counter()
    deadline = _Deadline(start, timeout)
    params = _check_inputs(gripper, params)
    timings = dict.fromkeys(TIMING_KEYS, 0.0)
    counts = dict.fromkeys(COUNT_KEYS, 0)
    verdicts = {}

    if decomposition is None:
        decomposition = decompose(vertices, faces, params.decomposition)
        timings['decomposition'] = time.perf_counter() - start
    deadline.check('the decomposition')
    mesh = decomposition.mesh
    labels = np.asarray(decomposition.face_labels, dtype=np.int64)
    counts['surfaces_found'] = len(decomposition.regions)

    # ---- postures, pad closing and collision filtering
    stage = time.perf_counter()
    regions = _graspable(decomposition, params, gripper)
    counts['surfaces_graspable'] = len(regions)
    postures = []
    for region, frame in regions:
        if SurfaceType(int(region.surface_type)) in GRASPABLE_TYPES:
            postures.extend(postures_for_region(region, gripper))
            if frame is not None:
                postures.extend(flat_postures(frame, gripper, PATCH_FIRST_INDEX))
        elif isinstance(frame, CylinderFrame):
            postures.extend(near_cylinder_postures(frame))
        else:
            postures.extend(flat_postures(frame, gripper))
    counts['candidates_generated'] = len(postures)
    reference, torque_scale = torque_reference_and_scale(mesh)
    deadline.check('posture generation')

    d = gripper.indentation_depth
    candidates = []
    for posture in postures:
        if posture.nominal_opening is not None and (
                posture.nominal_opening > gripper.max_opening
                or posture.nominal_opening - 2.0 * d < gripper.min_opening):
            counts['rejected_opening'] += 1
            verdicts[(posture.surface_id, posture.index)] = 'rejected_opening'
        else:
            candidates.append(posture)
    feasible = []
    if candidates:
        geometry = _mesh_tools(mesh).geometry()
        closed = geometry.close_pads(gripper, np.array([p.position for p in candidates]),
                                     np.array([p.rotation for p in candidates]))
        deadline.check('closing the pads on the mesh')
        for i, posture in enumerate(candidates):
            deadline.check('collision checking')
            verdict = _check_candidate(posture, closed, i, geometry, gripper, params,
                                       decomposition, labels)
            if verdict is None:
                feasible.append((posture, i))
            else:
                counts[verdict] += 1
                verdicts[(posture.surface_id, posture.index)] = verdict
    timings['postures'] = time.perf_counter() - stage

    # ---- contact patches, wrench sets, quality
    stage = time.perf_counter()
    scored = []
    if feasible:
        contact_model = _ContactModel(decomposition, gripper, params)
        pads = [_pad_frames(closed, i, posture.rotation) for posture, i in feasible]
        patches = contact_model.patches(
            np.concatenate([pad['centres'] for pad in pads]),
            np.concatenate([pad['normals'] for pad in pads]),
            np.concatenate([pad['xs'] for pad in pads]),
            np.concatenate([pad['points'] for pad in pads]),
            np.concatenate([closed['center_face'][i] for _, i in feasible]))
        deadline.check('contact modelling')
        for k, (posture, i) in enumerate(feasible):
            deadline.check('quality evaluation')
            grasp = _score(posture, closed, i, pads[k]['xs'], tuple(patches[2 * k:2 * k + 2]),
                           gripper, params, reference, torque_scale)
            if grasp is None:
                counts['rejected_quality'] += 1
                verdicts[(posture.surface_id, posture.index)] = 'rejected_quality'
            else:
                scored.append(grasp)
    scored.sort(key=ranking_key([g.quality for g in scored]))
    counts['feasible'] = len(scored)
    for grasp in scored:
        verdicts[(grasp.surface_id, grasp.candidate_index)] = 'feasible'
    grasps = [dataclasses.replace(g, rank=rank)
              for rank, g in enumerate(scored[:params.max_grasps], start=1)]
    timings['quality'] = time.perf_counter() - stage
    timings['total'] = time.perf_counter() - start
    return PlanResult(grasps=grasps, decomposition=decomposition, counts=counts,
                      timings=timings, torque_scale=torque_scale, torque_reference=reference,
                      verdicts=verdicts)


def ranking_key(qualities):
    """
    Return the sort key of grasps, best first, for a list of their qualities.

    ``qualities`` : sequence of float, the ranking metric of every grasp to be sorted. The key
    of a grasp (anything with ``quality``, ``surface_id``, ``candidate_index``) is its quality
    quantised in steps of ``tolerances.QUALITY_TIE_RELATIVE`` times the best quality (negated,
    so the best comes first), then the surface id and the candidate index: qualities equal up
    to round-off tie, and the tie goes to the lower (surface id, candidate index).
    """
    best = max((float(q) for q in qualities), default=0.0)
    step = tolerances.QUALITY_TIE_RELATIVE * best if best > 0.0 else 1.0

    def key(grasp):
        return (-round(float(grasp.quality) / step), int(grasp.surface_id),
                int(grasp.candidate_index))
    return key


def _check_candidate(posture, closed, i, geometry, gripper, params, decomposition, labels):
    """Return the name of the count that rejects candidate ``i``, or None when it passes."""
    d = gripper.indentation_depth
    offsets = closed['offset'][i]
    centre_faces = closed['center_face'][i]
    if not np.all(np.isfinite(offsets)) or np.any(centre_faces < 0):
        return 'rejected_off_surface'
    width = float(closed['width'][i])
    if width > gripper.max_opening or width - 2.0 * d < gripper.min_opening:
        return 'rejected_opening'
    pads = (0, 1) if posture.both_pads_on_target else (0,)
    target = posture.surface_id
    for pad in pads:
        # The pad first touches another surface, and its centre only after the indentation
        # depth: it would press on that surface instead (a shoulder beside a short neck).
        if (closed['center_gap'][i, pad] > d
                and labels[closed['touch_face'][i, pad]] != target):
            return 'rejected_collision'
    if any(labels[centre_faces[pad]] != target for pad in pads):
        return 'rejected_off_surface'
    position = closed['position'][i]
    rotation = posture.rotation
    if posture.both_pads_on_target:
        region = decomposition.regions[posture.surface_id]
        points = _centre_hits(closed, i, rotation)
        k1 = np.asarray(principal_curvatures_at(region, points)[0], dtype=np.float64)
        if not np.all(np.isfinite(k1)) or np.any(k1 > params.max_curvature):
            return 'rejected_curvature'
    if geometry.collides(gripper, position, rotation, width, clearance=d):
        return 'rejected_collision'
    return None


def _centre_hits(closed, i, rotation):
    """Return (2, 3) metres: where the pad centre rays of candidate ``i`` hit the mesh."""
    width = float(closed['width'][i])
    y_axis = rotation[:, 1]
    gaps = closed['center_gap'][i]
    position = closed['position'][i]
    return np.array([position + (-0.5 * width + gaps[0]) * y_axis,
                     position + (0.5 * width - gaps[1]) * y_axis])


def _pad_frames(closed, i, rotation):
    """Return the pad face centres, inward normals, x axes and centre hits (2, 3) of ``i``."""
    width = float(closed['width'][i])
    position = closed['position'][i]
    x_axis, y_axis = rotation[:, 0], rotation[:, 1]
    return {'centres': np.array([position - 0.5 * width * y_axis,
                                 position + 0.5 * width * y_axis]),
            'normals': np.array([y_axis, -y_axis]),
            'xs': np.array([x_axis, x_axis]),
            'points': _centre_hits(closed, i, rotation)}


def _score(posture, closed, i, xs, patches, gripper, params, reference, torque_scale):
    """Return the Grasp of a feasible candidate (rank set later), or None when it fails."""
    if any((not p.in_contact) or not p.area > 0.0 for p in patches):
        return None
    if params.e_n_model == 'stress':
        e_n = np.array([p.e_n for p in patches])
    else:
        e_n = np.array([p.e_n_ciocarlie for p in patches])
    if not np.all(np.isfinite(e_n)) or np.any(e_n <= 0.0):
        return None
    contact_points = np.array([p.centroid for p in patches])
    contact_normals = np.array([p.normal for p in patches])
    # Tangent frames from the gripper's x axis, so the linearised friction cones turn with the
    # object (rigid-motion invariance of the quality).
    wrenches = soft_finger_wrenches(contact_points, contact_normals, e_n,
                                    gripper.friction_coefficient, torque_scale,
                                    params.friction_edges, reference, tangents=xs)
    slices = contact_slices(2, wrenches_per_contact(params.friction_edges))
    value = float(getattr(quality_module, _METRICS[params.metric])(wrenches, slices))
    if not value > 0.0 or value < params.min_quality:
        return None
    return Grasp(rank=0, position=closed['position'][i].copy(),
                 rotation=posture.rotation.copy(), quality=value, opening_width=float(
                     closed['width'][i]), surface_id=posture.surface_id,
                 surface_type=posture.surface_type, contacts=tuple(patches),
                 candidate_index=posture.index, wrenches=wrenches, slices=tuple(slices),
                 metric=params.metric)
