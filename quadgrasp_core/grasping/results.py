"""
What the planner returns: ``Grasp``, ``PlanResult``, the ranking rule and the metric names.

Its settings are ``params.PlanParams``, its input a ``scene.Scene``.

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
from quadgrasp_core.grasping.metrics import METRICS, stored_value
from quadgrasp_core.mechanics import quality as quality_module
from scipy.spatial.transform import Rotation

#: Keys of ``PlanResult.timings`` (seconds).
TIMING_KEYS = ('postures', 'quality', 'selection', 'total')

#: The epsilon variants (``quality.epsilon_l1``, ``quality.epsilon_linf``).
EPSILON_METRICS = tuple(quality_module.METRICS)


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
    sample_grip_forces : (s,) float64, newtons, or None
        The minimum grip force of each robustness sample (inf: the sample fails a pose or
        obstacle check or no force holds; ``robustness.sample_grip_forces``); None: not
        evaluated.
    sample_squeeze_margins : (s,) float64, or None
        The squeeze margin of each robustness sample (``squeeze.squeeze_margins``: the factor
        by which friction could shrink before closing the pads slides or turns the object;
        inf: nothing to spend; ``robustness.sample_outcomes``); None: not evaluated.
    recommended_grip_force : float, newtons
        The force per finger to close with: ``PlanParams.safety_factor`` (1.5) times the
        largest minimum grip force of the nominal pose and the surviving robustness samples
        (the nominal one alone when the robustness was not evaluated), within the gripper's
        ``min_grip_force`` and ``max_grip_force`` (NaN: not evaluated). docs/holding.md,
        "Grip force per grasp".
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
    sample_grip_forces: np.ndarray = dataclasses.field(default=None, repr=False, compare=False)
    sample_squeeze_margins: np.ndarray = dataclasses.field(default=None, repr=False,
                                                           compare=False)
    recommended_grip_force: float = math.nan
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
            metric = quality_module.metric_by_name(name)
            cache[name] = float(metric(self.wrenches, self.slices))
        return cache[name]

    @property
    def quaternion_xyzw(self):
        """
        Return the orientation as a unit quaternion (x, y, z, w), w >= 0.

        q and -q are the same rotation: the sign is the one whose w is positive, or, where
        |w| <= 1e-9 (half turns, whose w is round-off), whose first of x, y, z beyond 1e-9
        is, so the same rotation gives the same four numbers.
        """
        quat = Rotation.from_matrix(self.rotation).as_quat()
        lead = next((i for i in (3, 0, 1, 2) if abs(quat[i]) > 1e-9), 3)
        if quat[lead] < 0.0:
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
    scene : scene.Scene
        The scene planned in (``scene.graspable`` is ``graspable``): the candidates'
        (``evaluate.evaluate_candidates``), then the one the grasps were selected for.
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
    scene: object = None

    @property
    def decomposition(self):
        """Return the decomposition planned on (``graspable.decomposition``)."""
        return self.graspable.decomposition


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
