"""
Planner settings: ``PlanParams`` (validated on creation; ``ParameterError`` when bad).

Settings only: what the planner works on (objects, support plane, obstacles) is the
``scene.Scene``. ``CANDIDATE_FIELDS`` are the fields that change the object-frame candidates
(a plan cache keeps candidates under them and the scene's support plane); the others only
select and rank them.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.metrics import DEFAULT_METRIC, METRICS
from quadgrasp_core.grasping.results import EPSILON_METRICS
from quadgrasp_core.vectors import unit_vector3, vector3

#: Default of ``PlanParams.safety_factor``: a grasp is returned when the force it closes with is
#: at least 1.5 times the force it needs. The minimum force is linear in the load, so 1.5
#: holds under a vertical acceleration of 0.5 g on top of gravity (lifting and stopping) or
#: with a friction coefficient 2/3 of the nominal one (docs/holding.md, "Grip force per
#: grasp").
GRIP_FORCE_SAFETY_FACTOR = 1.5

#: PlanParams fields that change the candidates (the object-frame part of a plan); the others
#: only select and rank them. The scene's support plane changes them too (it adds the top-down
#: support postures, ``postures.support_postures``): a plan cache keys candidates by both.
CANDIDATE_FIELDS = ('min_quality', 'surface_types', 'max_curvature', 'epsilon_metric',
                    'contact_model', 'e_n_model', 'friction_edges', 'standoff', 'surface_postures',
                    'contact_depth_key')
#: Choices of ``PlanParams.contact_depth``.
CONTACT_DEPTHS = ('fixed', 'force')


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
        Ranking metric, a name of ``metrics.METRICS``: ``'robust_margin'`` (default: the best
        predictor of physical success in bench/results/physics.md, docs/holding.md "A
        continuous robust quality"), ``'robust'``, ``'l1'``, ``'linf'`` or ``'margin'``; all
        are reported.
    contact_model : str
        ``'mesh'`` (sample the actual mesh under the pad) or ``'analytic'`` (from the quadric
        of the region under the pad centre). With ``'analytic'``, a pad whose centre lands on
        a region without a closed form (a type other than plane, ellipsoid and elliptic
        cylinder, or a non-convex one: the opposite pad of a plane posture, patch postures on
        other types) gets the mesh model instead; its patch says so (``method = 'mesh'``).
    e_n_model : str
        ``'stress'`` (e_n of the Winkler stress, the paper) or ``'ciocarlie'`` (8/15 sqrt(ab),
        the baseline).
    contact_depth : str
        ``'fixed'`` (default): every pad is pressed the gripper's ``indentation_depth``.
        ``'force'``: each pad is pressed only until it carries the force the grasps are
        closed with (``contact_force``: ``grip_force``; with ``auto_grip_force`` the
        gripper's ``min_grip_force``, the least it closes with), at most
        ``indentation_depth`` (docs/contact_model.md, "Depth from the grip force").
    friction_edges : int
        Edges of the linearised friction ellipsoid per contact (>= 3), see ``wrenches.py``.
    standoff : float, metres, or None
        Distance back along the approach axis from which the open gripper travels to the
        grasp (the approach path checked for collisions); None: the larger of 0.1 m
        (``approach.DEFAULT_STANDOFF``) and the gripper's ``finger_depth``.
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
    contact_pairs_first : bool
        True: the best grasp of every contact pair (centres within ``min_separation``,
        closing axes within ``min_separation_angle``) is ranked before the grasps that repeat
        a pair by another approach (``distinct.contact_pairs_first``); False: by quality only.
        Either way a grasp the metric predicts to fail (``metrics.Metric.viable``) comes after
        the others.
    mass : float, kg, or None
        Object mass; None: volume x ``density`` (of the closed mesh).
    density : float, kg/m^3
        Density used when ``mass`` is None.
    center_of_mass : (3,) float64, metres, or None
        Centre of mass in the mesh frame; None: the closed mesh's volume centroid.
    gravity : (3,) float64 unit or None
        Direction of gravity in the mesh frame; None: against the scene's support plane
        normal when there is one, else -z.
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
    auto_grip_force : bool
        False: grasps are checked at the gripper's ``grip_force`` and those needing more than
        ``grip_force`` / ``safety_factor`` are rejected. True: the planner chooses the force
        per grasp (``Grasp.recommended_grip_force``), up to ``max_grip_force``: only grasps
        needing more than ``max_grip_force`` / ``safety_factor`` are rejected
        (``weight.check_force``).
    safety_factor : float, >= 1
        Factor of safety on the load: a returned grasp needs at most the force it closes with
        (``grip_force``, or ``max_grip_force`` in auto mode) divided by this; its recommended
        grip force is this times what it needs (``weight.needed_force_limit``). 1.0 returns
        grasps that hold the static weight at exactly the grip force.

    """

    max_grasps: int = 10
    min_quality: float = 0.0
    surface_types: object = None
    max_curvature: float = 200.0
    metric: str = DEFAULT_METRIC
    contact_model: str = 'mesh'
    e_n_model: str = 'stress'
    contact_depth: str = 'fixed'
    friction_edges: int = 8
    standoff: object = None
    approach_direction: object = None
    max_approach_angle: float = math.pi
    keep_twins: bool = False
    surface_postures: bool = True
    min_separation: float = 0.01
    min_separation_angle: float = math.radians(15.0)
    contact_pairs_first: bool = True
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
    auto_grip_force: bool = False
    safety_factor: float = GRIP_FORCE_SAFETY_FACTOR

    @property
    def epsilon_metric(self):
        """Return the epsilon variant computed for every candidate (``'l1'`` or ``'linf'``)."""
        return self.metric if self.metric in EPSILON_METRICS else 'l1'

    @property
    def contact_depth_key(self):
        """Return what of the fields sets the pads' depth: ``'fixed'`` or ``('force', auto)``."""
        if self.contact_depth == 'fixed':
            return 'fixed'
        return ('force', bool(self.auto_grip_force))

    def contact_force(self, gripper):
        """
        Return the normal force (N) each pad is pressed to, or None for the fixed depth.

        With ``contact_depth = 'force'``: the gripper's ``grip_force``, or with
        ``auto_grip_force`` its ``min_grip_force`` (the least force a recommended one can be:
        e_n grows with the force, so the least is the conservative one), its ``grip_force``
        when that is 0 (no least force published).
        """
        if self.contact_depth == 'fixed':
            return None
        if self.auto_grip_force and gripper.min_grip_force > 0.0:
            return float(gripper.min_grip_force)
        return float(gripper.grip_force)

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
        if self.contact_depth not in CONTACT_DEPTHS:
            raise ParameterError(f'contact_depth must be one of {CONTACT_DEPTHS}, got '
                                 f'{self.contact_depth!r}')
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
            if value is not None:
                vec = unit_vector3(name, value) if unit else vector3(name, value)
                object.__setattr__(self, name, tuple(float(v) for v in vec))

        number('standoff', 0.0, 2.0, optional=True)
        vector('approach_direction', unit=True)
        number('max_approach_angle', 0.0, math.pi)
        if not isinstance(self.keep_twins, (bool, np.bool_)):
            raise ParameterError(f'keep_twins must be a bool, got {self.keep_twins!r}')
        if not isinstance(self.surface_postures, (bool, np.bool_)):
            raise ParameterError(
                f'surface_postures must be a bool, got {self.surface_postures!r}')
        number('min_separation', 0.0, 2.0)
        number('min_separation_angle', 0.0, math.pi)
        if not isinstance(self.contact_pairs_first, (bool, np.bool_)):
            raise ParameterError(
                f'contact_pairs_first must be a bool, got {self.contact_pairs_first!r}')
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
        if not isinstance(self.auto_grip_force, (bool, np.bool_)):
            raise ParameterError(
                f'auto_grip_force must be a bool, got {self.auto_grip_force!r}')
        object.__setattr__(self, 'auto_grip_force', bool(self.auto_grip_force))
        number('safety_factor', 1.0, 10.0)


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


def _finite_number(value):
    return (not isinstance(value, bool) and isinstance(value, (int, float, np.floating))
            and math.isfinite(value))
