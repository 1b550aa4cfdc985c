"""
What the planner takes and returns: ``PlanParams``, ``Grasp``, ``PlanResult``, the ranking rule.

Ranking (``ranking_key``): by quality descending, qualities compared after quantising them in
steps of ``tolerances.QUALITY_TIE_RELATIVE`` (1e-9) of the best quality, so values equal up to
round-off (symmetric twins) tie and keep the same order under a change of units or a rigid
motion of the object; ties go to the lower (surface id, candidate index). Ranks are 1-based.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping import quality as quality_module
from quadgrasp_core.grasping.metrics import METRICS, stored_value
from scipy.spatial.transform import Rotation

#: Keys of ``PlanResult.timings`` (seconds).
TIMING_KEYS = ('postures', 'quality', 'selection', 'total')

_METRICS = {'l1': 'epsilon_l1', 'linf': 'epsilon_linf'}
#: The built-in ranking metrics (``metrics.METRICS`` holds them and any registered later): the
#: two epsilons of the paper, the weight margin (how many times its own weight the grasp holds
#: at the gripper's grip force) and the robust score (fraction of perturbed object poses and
#: friction values under which the grasp still holds).
RANKING_METRICS = METRICS.names()
#: PlanParams fields that change the candidates (the object-frame part of a plan); the others
#: only select and rank them, so a plan cache keeps candidates under these fields alone. The
#: support plane is one: it adds the top-down support postures (``postures.support_postures``).
CANDIDATE_FIELDS = ('min_quality', 'surface_types', 'max_curvature', 'epsilon_metric',
                    'contact_model', 'e_n_model', 'friction_edges', 'standoff', 'support_plane',
                    'surface_postures')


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
        Region types to plan on; None: all of ``posture_generators.graspable_types()``.
    max_curvature : float, 1/m
        Curvature threshold of regions and contacts (200 1/m: radius 5 mm).
    metric : str
        Ranking metric, a name of ``metrics.METRICS``: ``'robust'`` (default: the best predictor
        of physical success in bench/results/physics.md, Spearman 0.57 against 0.53 for the
        epsilons, rank-1 held on all 17 objects that fit), ``'l1'``, ``'linf'`` or
        ``'margin'``; all are reported.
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
    standoff : float, metres, or None
        Distance back along the approach axis from which the open gripper travels to the
        grasp (the approach path checked for collisions); None: the larger of 0.1 m
        (``reach.DEFAULT_STANDOFF``) and the gripper's ``finger_depth``.
    support_plane : grasping.reach.SupportPlane or None
        Plane the object stands on, in the mesh frame (normal into free space); no gripper
        part may come within ``gripper.support_clearance`` of it along the approach.
    approach_direction : (3,) float64 unit or None
        Preferred approach direction in the mesh frame; None: any.
    max_approach_angle : float, radians, in [0, pi]
        Largest angle between a grasp's approach axis and ``approach_direction``.
    surface_postures : bool
        Also sample the surface postures (``postures.surface_postures``: a pad laid on points
        of every convex region, an extension beyond the paper); False: the quadric postures
        and their documented extensions only.
    keep_twins : bool
        False: of two grasps that differ by a half turn about the approach axis (the same
        pads of a symmetric gripper) only the better ranked is returned; True keeps both.
    min_separation : float, metres; min_separation_angle : float, radians
        Non-maximum suppression: no returned grasp lies within both of a better one
        (0 disables it).
    mass : float, kg, or None
        Object mass; None: volume x ``density`` (of the closed mesh).
    density : float, kg/m^3
        Density used when ``mass`` is None.
    center_of_mass : (3,) float64, metres, or None
        Centre of mass in the mesh frame; None: the closed mesh's volume centroid.
    gravity : (3,) float64 unit or None
        Direction of gravity in the mesh frame; None: against the support plane's normal when
        there is one, else -z.
    gravity_cone : float, radians, in [0, pi / 2)
        The grasp must hold the weight for every gravity direction within this angle of
        ``gravity`` (the tilt of lifting and moving).
    robust_candidates : int
        Grasps whose robustness is estimated (>= 0): with ``metric='robust'`` the leading
        candidates by weight margin (ranked by it), else the first returned grasps (reported).
    robust_samples : int
        Perturbations per candidate for the robustness (>= 1).
    position_sigma : float, metres; angle_sigma : float, radians; friction_sigma : float
        Standard deviations of the object pose and of the friction coefficient (relative)
        in the robustness samples.
    seed : int
        Seed of the robustness samples (same seed, same result).
    obstacles : tuple of Obstacle
        Other geometry in the mesh frame (given as ``Obstacle`` or ``(vertices (n, 3) float64
        m, faces (m, 3) int64)`` pairs; stored as ``Obstacle``): no gripper part may meet one
        at the grasp or along its approach (``rejected_obstacle``). Default: none.

    """

    max_grasps: int = 10
    min_quality: float = 0.0
    surface_types: object = None
    max_curvature: float = 200.0
    metric: str = 'robust'
    contact_model: str = 'mesh'
    e_n_model: str = 'stress'
    friction_edges: int = 8
    standoff: object = None
    support_plane: object = None
    approach_direction: object = None
    max_approach_angle: float = math.pi
    keep_twins: bool = False
    surface_postures: bool = True
    min_separation: float = 0.01
    min_separation_angle: float = math.radians(15.0)
    mass: object = None
    density: float = 500.0
    center_of_mass: object = None
    gravity: object = None
    gravity_cone: float = math.radians(10.0)
    robust_candidates: int = 10
    robust_samples: int = 16
    position_sigma: float = 0.002
    angle_sigma: float = math.radians(2.0)
    friction_sigma: float = 0.1
    seed: int = 0
    obstacles: tuple = ()

    @property
    def epsilon_metric(self):
        """Return the epsilon variant computed for every candidate (``'l1'`` or ``'linf'``)."""
        return self.metric if self.metric in _METRICS else 'l1'

    def candidate_key(self):
        """Return the fields that change the candidates (``CANDIDATE_FIELDS``), as a tuple."""
        return tuple(getattr(self, name) for name in CANDIDATE_FIELDS)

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
        if self.metric not in METRICS:
            raise ParameterError(f'metric must be one of {METRICS.names()}, got '
                                 f'{self.metric!r}')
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
            object.__setattr__(self, 'surface_types', _surface_types(self.surface_types))
        self._check_execution_fields()

    def _check_execution_fields(self):
        """Validate the fields of grasp execution and weight (issue-10/11 parameters)."""
        def number(name, lo, hi, lo_open=False, hi_open=False, optional=False):
            value = getattr(self, name)
            if value is None and optional:
                return
            if not _finite_number(value) or value < lo or value > hi or (
                    lo_open and value == lo) or (hi_open and value == hi):
                raise ParameterError(
                    f'{name} must be a finite number in {"(" if lo_open else "["}{lo:g}, {hi:g}'
                    f'{")" if hi_open else "]"}, got {value!r}')
            object.__setattr__(self, name, float(value))

        def integer(name, lo, hi):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not (
                    lo <= value <= hi):
                raise ParameterError(f'{name} must be an integer in [{lo}, {hi}], got {value!r}')
            object.__setattr__(self, name, int(value))

        def vector(name, unit):
            value = getattr(self, name)
            if value is None:
                return
            try:
                vec = np.asarray(value, dtype=np.float64).reshape(3)
            except (TypeError, ValueError):
                raise ParameterError(f'{name} must be a (3,) vector or None, got {value!r}') \
                    from None
            if not np.all(np.isfinite(vec)):
                raise ParameterError(f'{name} must be finite, got {value!r}')
            if unit:
                # Scaled by the largest component first: no overflow for huge components.
                largest = float(np.max(np.abs(vec)))
                scaled = vec / largest if largest > 0.0 else vec
                length = float(np.linalg.norm(scaled))
                if largest * length < tolerances.ZERO_VECTOR_NORM:
                    raise ParameterError(f'{name} must be a non-zero vector (or None), got '
                                         f'{value!r}')
                vec = scaled / length
            object.__setattr__(self, name, tuple(float(v) for v in vec))

        number('standoff', 0.0, 2.0, optional=True)
        if self.support_plane is not None and not all(
                hasattr(self.support_plane, key) for key in ('normal', 'offset')):
            raise ParameterError(f'support_plane must be a grasping.reach.SupportPlane or None, '
                                 f'got {self.support_plane!r}')
        vector('approach_direction', unit=True)
        number('max_approach_angle', 0.0, math.pi)
        if not isinstance(self.keep_twins, (bool, np.bool_)):
            raise ParameterError(f'keep_twins must be a bool, got {self.keep_twins!r}')
        if not isinstance(self.surface_postures, (bool, np.bool_)):
            raise ParameterError(
                f'surface_postures must be a bool, got {self.surface_postures!r}')
        number('min_separation', 0.0, 2.0)
        number('min_separation_angle', 0.0, math.pi)
        number('mass', 0.0, 1.0e4, lo_open=True, optional=True)
        number('density', 0.0, 1.0e5, lo_open=True)
        vector('center_of_mass', unit=False)
        vector('gravity', unit=True)
        number('gravity_cone', 0.0, 0.5 * math.pi, hi_open=True)
        integer('robust_candidates', 0, 1000)
        integer('robust_samples', 1, 10000)
        number('position_sigma', 0.0, 0.1)
        number('angle_sigma', 0.0, 0.5 * math.pi)
        number('friction_sigma', 0.0, 1.0)
        integer('seed', 0, 2 ** 63 - 1)
        object.__setattr__(self, 'obstacles', _obstacles(self.obstacles))


class Obstacle:
    """
    A triangle mesh the gripper must not touch (mesh frame), hashable by its content.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Finite vertex coordinates.
    faces : (m, 3) int64
        Vertex indices of each triangle (m >= 1).

    Notes
    -----
    Equal (and hashed alike) when the arrays are equal (``meshes.mesh_digest``); the arrays
    are read-only copies. ``geometry()`` builds its collision model once.

    """

    __slots__ = ('vertices', 'faces', 'digest', '_geometry')

    def __init__(self, vertices, faces):
        try:
            v = np.array(vertices, dtype=np.float64)
            f = np.array(faces)
        except (TypeError, ValueError):
            raise ParameterError('an obstacle must be (vertices (n, 3), faces (m, 3)) '
                                 'arrays') from None
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.all(np.isfinite(v)):
            raise ParameterError(f'obstacle vertices must be a finite (n, 3) array with n >= 3, '
                                 f'got shape {v.shape}')
        if (f.ndim != 2 or f.shape[1] != 3 or len(f) < 1
                or not np.issubdtype(f.dtype, np.integer)):
            raise ParameterError(f'obstacle faces must be an integer (m, 3) array with m >= 1, '
                                 f'got shape {f.shape} of {f.dtype}')
        f = f.astype(np.int64)
        if f.min() < 0 or f.max() >= len(v):
            raise ParameterError(f'obstacle faces index vertices 0..{len(v) - 1}, got '
                                 f'{f.min()}..{f.max()}')
        v.flags.writeable = False
        f.flags.writeable = False
        self.vertices, self.faces = v, f
        self.digest = mesh_digest(v, f)
        self._geometry = None

    def geometry(self):
        """Return the ``collision.ObjectGeometry`` of the obstacle (built on first use)."""
        if self._geometry is None:
            from quadgrasp_core.grasping.collision import ObjectGeometry
            from quadgrasp_core.grasping.rays import RayScene
            self._geometry = ObjectGeometry(RayScene(self.vertices, self.faces))
        return self._geometry

    def __eq__(self, other):
        """Return True for an obstacle of the same vertices and faces."""
        return isinstance(other, Obstacle) and other.digest == self.digest

    def __hash__(self):
        """Return the hash of the content digest."""
        return hash(self.digest)

    def __repr__(self):
        """Return a short description (size and digest)."""
        return (f'Obstacle({len(self.vertices)} vertices, {len(self.faces)} faces, '
                f'{self.digest[:8]})')


def _obstacles(values):
    """Return a tuple of Obstacle from Obstacles or (vertices, faces) pairs."""
    if values is None:
        return ()
    try:
        items = list(values)
    except TypeError:
        raise ParameterError(f'obstacles must be a sequence of (vertices, faces), got '
                             f'{values!r}') from None
    out = []
    for item in items:
        if isinstance(item, Obstacle):
            out.append(item)
            continue
        try:
            vertices, faces = item
        except (TypeError, ValueError):
            raise ParameterError('each obstacle must be an Obstacle or a (vertices, faces) '
                                 'pair') from None
        out.append(Obstacle(vertices, faces))
    return tuple(out)


def _surface_types(values):
    """Return a frozenset of SurfaceType from integral values; ParameterError otherwise."""
    try:
        items = list(values)
    except TypeError:
        raise ParameterError(f'surface_types must be a collection of SurfaceType values, got '
                             f'{values!r}') from None
    types = set()
    for value in items:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ParameterError(
                f'surface_types must hold integral SurfaceType values (0-10), got {value!r} '
                f'in {values!r}')
        try:
            types.add(SurfaceType(int(value)))
        except ValueError:
            raise ParameterError(f'surface_types: {value!r} is no SurfaceType (0-10)') from None
    return frozenset(types)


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
        The value of the ranking metric (``ranking_metric``; dimensionless).
    epsilon : float
        The Ferrari-Canny epsilon of the ``metric`` variant (``'l1'`` or ``'linf'``).
    quality_l1, quality_linf : float (properties)
        Both epsilon variants; the one not computed for ranking is computed on first access.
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
    metric : str
        The epsilon variant of ``epsilon``.
    ranking_metric : str
        The metric ``quality`` holds (a name of ``metrics.METRICS``).
    pregrasp_distance : float, metres
        Standoff of the pre-grasp pose: the open gripper starts this far back along -z.
    approach_angle : float, radians
        Angle between the approach axis and the requested direction (NaN when none).
    support_clearance : float, metres
        Lowest distance of the gripper above the support plane along the approach (inf when
        there is no plane).
    min_grip_force : float, newtons
        Smallest force per finger that holds the weight over the gravity cone (NaN: not
        evaluated).
    weight_margin : float
        ``grip_force / min_grip_force`` (NaN: not evaluated).
    robustness : float
        Fraction of perturbed samples that still hold, in [0, 1] (NaN: not evaluated).
    metric_values : dict of str to float
        Values of the registered metrics that no attribute above holds (``metrics.Metric``
        with ``compute``), filled by the selection stage.
    metrics : dict of str to float (property)
        The value of every registered metric (``metrics.METRICS`` order; NaN: not evaluated);
        ``known_metrics``: the same without computing the epsilon variant not ranked by (NaN).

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
    epsilon: float = math.nan
    ranking_metric: str = 'l1'
    pregrasp_distance: float = math.nan
    approach_angle: float = math.nan
    support_clearance: float = math.inf
    min_grip_force: float = math.nan
    weight_margin: float = math.nan
    robustness: float = math.nan
    metric_values: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @property
    def metrics(self):
        """Return ``{name: value}`` of every registered metric (NaN: not evaluated)."""
        return {name: stored_value(self, name) for name in METRICS}

    @property
    def known_metrics(self):
        """Return ``metrics`` without computing anything (NaN for values not computed yet)."""
        return {name: stored_value(self, name, compute=False) for name in METRICS}

    def computed_epsilon(self, name):
        """Return the epsilon variant ``name`` if computed (ranked by or asked for), else NaN."""
        if name == self.metric:
            return self.epsilon
        return self.__dict__.get('_epsilon_cache', {}).get(name, math.nan)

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
            return self.epsilon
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
    candidates : list of Grasp
        Every candidate that passed the object-frame checks, best epsilon first (what the
        selection stage filters and ranks; a plan cache keeps it).
    graspable : objects.GraspableObject
        The prepared object planned on (``decomposition`` is its decomposition).
    graspable_regions : list of decomposition.surfaces.Region
        The regions postures were generated for, in id order (markers and pictures draw them).
    counts : dict of str to int
        ``rejections.COUNT_KEYS``; ``feasible`` counts grasps that passed every check (before
        the ``max_grasps`` cut).
    timings : dict of str to float
        ``TIMING_KEYS``, seconds of this plan (the object was decomposed when it was
        prepared: ``graspable.decomposition.timings``).
    torque_scale : float, metres
        Length the torques were divided by (see the module docstring).
    torque_reference : (3,) float64, metres
        Point the torques were taken about.
    mass : float, kg; center_of_mass : (3,) float64, metres; gravity : (3,) float64, unit
        The load the selection held the grasps against (NaN before the selection).
    warning : str
        What the selection assumed (the mass of an open mesh), '' when nothing.
    verdicts : dict of (int, int) to str
        For every candidate, keyed by (surface_id, candidate index): the count that rejected it
        (``'rejected_opening'``, ...) or ``'feasible'``.

    """

    grasps: list
    candidates: list
    graspable: object
    graspable_regions: list
    counts: dict
    timings: dict
    torque_scale: float
    torque_reference: np.ndarray
    verdicts: dict = dataclasses.field(default_factory=dict)
    mass: float = math.nan
    center_of_mass: np.ndarray = dataclasses.field(
        default_factory=lambda: np.full(3, np.nan))
    gravity: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    warning: str = ''

    @property
    def decomposition(self):
        """Return the decomposition planned on (``graspable.decomposition``)."""
        return self.graspable.decomposition


def _finite_number(value):
    return (not isinstance(value, bool) and isinstance(value, (int, float, np.floating))
            and math.isfinite(value))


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
