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
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping import quality as quality_module
from scipy.spatial.transform import Rotation

#: Keys of ``PlanResult.timings`` (seconds).
TIMING_KEYS = ('postures', 'quality', 'total')

_METRICS = {'l1': 'epsilon_l1', 'linf': 'epsilon_linf'}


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

    """

    max_grasps: int = 10
    min_quality: float = 0.0
    surface_types: object = None
    max_curvature: float = 200.0
    metric: str = 'l1'
    contact_model: str = 'mesh'
    e_n_model: str = 'stress'
    friction_edges: int = 8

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
            object.__setattr__(self, 'surface_types', _surface_types(self.surface_types))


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
    verdicts : dict of (int, int) to str
        For every candidate, keyed by (surface_id, candidate index): the count that rejected it
        (``'rejected_opening'``, ...) or ``'feasible'``.

    """

    grasps: list
    graspable: object
    graspable_regions: list
    counts: dict
    timings: dict
    torque_scale: float
    torque_reference: np.ndarray
    verdicts: dict = dataclasses.field(default_factory=dict)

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
