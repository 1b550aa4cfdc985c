"""
The ranking metrics by name (``METRICS``): what the selection stage ranks by and reports.

A ``Metric`` gives its unit and description (the comments of the .srv, JSON and database
fields of every metric come from here), where a grasp keeps its value (a ``Grasp`` attribute
for the built-ins, else ``Grasp.metric_values``, filled by the selection stage with
``compute``) and whether it needs the robustness of the leading candidates. Values are >= 0,
larger is better, NaN: not evaluated (ranks last). Adding a metric is one registration:
``METRICS.register('name', Metric(...))``.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.registry import Registry

__all__ = ['DEFAULT_METRIC', 'Metric', 'METRICS', 'metric_values', 'robust_log_margin_values',
           'ROBUST_LOG_MARGIN_SATURATION', 'robust_margin_values', 'robust_margins',
           'robust_squeeze_margin_values', 'ROBUST_SQUEEZE_TIE_WEIGHT',
           'ROBUST_MARGIN_EPSILON_WEIGHT', 'ROBUST_MARGIN_QUANTILE', 'ROBUST_MARGIN_SATURATION',
           'sample_margins', 'squeeze_held_samples', 'stored_value']

#: The quantile of the robustness samples' weight margins that ``robust_margin`` takes, and
#: the margin it saturates at (the recommended grip force's safety factor,
#: ``selection.weight.GRIP_FORCE_SAFETY_FACTOR``; a test checks they agree): a grasp whose
#: samples hold 1.5 times its weight is not made likelier to hold by holding ten times it; its
#: epsilon orders it further (docs/holding.md, "A continuous robust quality": the choice,
#: measured).
ROBUST_MARGIN_QUANTILE = 0.25
ROBUST_MARGIN_SATURATION = 1.5
#: Weight of the epsilon in ``robust_margin``: epsilons are below about 0.1, so the term (at
#: most about 1e-4) only orders grasps whose saturated margins are equal or nearly so.
ROBUST_MARGIN_EPSILON_WEIGHT = 1.0e-3
#: The weight margin at which a sample's term of ``robust_log_margin`` saturates (at 1): a
#: sample holding this many times its weight counts as fully safe (docs/holding.md, "A
#: log-margin robust quality").
ROBUST_LOG_MARGIN_SATURATION = 100.0
#: Weight of ``robust_log_margin`` in ``robust_squeeze_margin``: the term (at most 0.01) orders
#: the grasps whose squeeze margins zero or nearly zero every sample by their weight margins
#: instead of leaving them tied at 0 for the epsilon to order (docs/grasp_quality.md, "The
#: squeeze in the robust quality", item 5).
ROBUST_SQUEEZE_TIE_WEIGHT = 0.01
# Least force a sample's margin is divided by, newtons: a sample holding at no force (no
# weight) gets a large finite margin, not a division by zero.
_LEAST_FORCE = 1.0e-9


@dataclasses.dataclass(frozen=True)
class Metric:
    """
    One ranking metric (see the module docstring).

    Attributes
    ----------
    description : str
        What it measures, in a line.
    unit : str
        Its unit (``'1'``: dimensionless).
    attribute : str or None
        The ``Grasp`` attribute that holds its value (the built-ins); None: ``compute``.
    compute : callable or None
        ``compute(grasps, context) -> (k,) float64`` for the grasps that passed the selection
        checks (``context``: ``ranking.SelectionContext``); the value is kept in
        ``Grasp.metric_values``. Exactly one of ``attribute`` and ``compute`` is given.
    needs_robustness : bool
        Ranking by it first estimates the robustness of the ``robust_candidates`` leading
        candidates by weight margin (``robustness.robustness``).
    cached : callable or None
        For an ``attribute`` computed on first access at a cost (the epsilon variant not
        ranked by): ``cached(grasp) -> value`` without computing it (NaN when not yet).
    viable : callable or None
        ``viable(grasps, context) -> (k,) bool``: False for a grasp that by this metric's own
        terms no robustness sample holds (a predicted failure), True where one does or the
        samples were not drawn; the ranking never orders a grasp it marks False before one it
        marks True (``ranking.select_grasps``). None: every grasp counts as viable.

    """

    description: str
    unit: str
    attribute: object = None
    compute: object = None
    needs_robustness: bool = False
    cached: object = None
    viable: object = None

    def __post_init__(self):
        """Check that exactly one of ``attribute`` and ``compute`` is given."""
        if (self.attribute is None) == (self.compute is None):
            raise ParameterError('a ranking metric needs exactly one of attribute (a Grasp '
                                 'attribute) and compute (a function of the grasps)')
        if self.compute is not None and not callable(self.compute):
            raise ParameterError(f'compute must be callable, got {self.compute!r}')
        if self.viable is not None and not callable(self.viable):
            raise ParameterError(f'viable must be callable, got {self.viable!r}')


#: The ranking metrics, in the order of the .srv's ``metric_names`` and the JSON's ``metrics``.
METRICS = Registry('ranking metric')
#: Name of the metric ``PlanParams`` ranks by unless told otherwise.
DEFAULT_METRIC = 'robust_squeeze_margin'
METRICS.register('l1', Metric('Ferrari-Canny epsilon, L1 (sum) bound on the normal forces',
                              '1', attribute='quality_l1',
                              cached=lambda grasp: grasp.computed_epsilon('l1')))
METRICS.register('linf', Metric('Ferrari-Canny epsilon, L-infinity (max) bound on the normal '
                                'forces', '1', attribute='quality_linf',
                                cached=lambda grasp: grasp.computed_epsilon('linf')))
METRICS.register('margin', Metric('grip_force / min_grip_force: how many times its weight the '
                                  'grasp holds', '1', attribute='weight_margin'))
METRICS.register('robust', Metric('fraction of perturbed object poses and friction values '
                                  'under which the grasp still holds, in [0, 1]', '1',
                                  attribute='robustness', needs_robustness=True))


def sample_margins(forces, grip_force):
    """
    Return (k, s) float64: each robustness sample's weight margin ``grip_force / force``.

    ``forces`` : (k, s) float64 newtons, the samples' minimum grip forces (inf: the sample
    fails, margin 0).
    """
    forces = np.asarray(forces, dtype=np.float64)
    if forces.ndim != 2 or forces.shape[1] == 0:
        raise ParameterError(f'forces must be (k, s) with s >= 1, got shape {forces.shape}')
    return float(grip_force) / np.maximum(forces, _LEAST_FORCE)


def robust_margins(forces, grip_force, quantile=ROBUST_MARGIN_QUANTILE):
    """
    Return (k,) float64: the lower ``quantile`` of each grasp's samples' weight margins.

    ``forces`` as for ``sample_margins``; the quantile interpolates linearly between order
    statistics (``numpy.quantile``'s default).
    """
    return np.quantile(sample_margins(forces, grip_force), quantile, axis=1)


def robust_log_margin_values(forces, grip_force, margin_force=None,
                             saturation=ROBUST_LOG_MARGIN_SATURATION):
    """
    Return (k,) float64 in [0, 1]: the ``robust_log_margin`` metric of grasps.

    The mean over the samples of ``clip(log(m_i) / log(S), 0, 1)``: ``m_i`` the sample's weight
    margin against ``margin_force`` (default ``grip_force``), 0 for a sample that does not hold
    at ``grip_force`` (``forces`` (k, s) newtons, inf: fails), ``S`` ``saturation`` (> 1).
    A sample that holds just its weight adds 0, one that holds ``S`` times it adds 1 / s
    (docs/holding.md, "A log-margin robust quality").
    """
    margins = _held_margins(np.asarray(forces, dtype=np.float64), grip_force, margin_force)
    return _log_terms(margins, saturation).mean(axis=1)


def robust_squeeze_margin_values(forces, squeeze, grip_force, margin_force=None,
                                 saturation=ROBUST_LOG_MARGIN_SATURATION,
                                 tie_weight=ROBUST_SQUEEZE_TIE_WEIGHT):
    """
    Return (k,) float64 in [0, 1 + tie_weight]: the ``robust_squeeze_margin`` metric of grasps.

    ``robust_log_margin_values`` with each sample's weight margin ``m_i`` replaced by
    ``min(m_i, q_i)``: ``q_i`` its squeeze margin (``squeeze`` (k, s), the factor by which
    friction could shrink before closing the pads slides or turns the object, inf: none to
    spend; ``candidates.squeeze.squeeze_margins``). Both are factors on the friction the
    sample holds with, so the smaller one is its margin; a sample the squeeze pushes out of
    the friction cone (``q_i < 1``) adds 0 (docs/grasp_quality.md, "The squeeze in the robust
    quality"); plus ``tie_weight`` times ``robust_log_margin``, which orders the grasps the
    squeeze zeroes by their weight margins (``ROBUST_SQUEEZE_TIE_WEIGHT``). Other arguments as
    ``robust_log_margin_values``.
    """
    forces, squeeze = _forces_and_squeeze(forces, squeeze)
    if not (math.isfinite(tie_weight) and tie_weight >= 0.0):
        raise ParameterError(f'tie_weight must be a finite weight >= 0, got {tie_weight!r}')
    margins = _held_margins(forces, grip_force, margin_force)
    squeezed = _log_terms(np.minimum(margins, squeeze), saturation).mean(axis=1)
    if tie_weight == 0.0:
        return squeezed
    return squeezed + tie_weight * _log_terms(margins, saturation).mean(axis=1)


def squeeze_held_samples(forces, squeeze, grip_force, margin_force=None):
    """
    Return (k, s) bool: the samples ``robust_squeeze_margin`` counts as holding.

    Those whose margin ``min(m_i, q_i)`` exceeds 1 (arguments as
    ``robust_squeeze_margin_values``): they hold their weight at ``grip_force`` and their
    squeeze leaves them in place, so their term of the metric is above 0. A grasp with none
    is a predicted failure: its value is the tie term alone.
    """
    forces, squeeze = _forces_and_squeeze(forces, squeeze)
    return np.minimum(_held_margins(forces, grip_force, margin_force), squeeze) > 1.0


def _forces_and_squeeze(forces, squeeze):
    """Return the samples' forces and squeeze margins as float64 arrays of one (k, s) shape."""
    forces = np.asarray(forces, dtype=np.float64)
    squeeze = np.asarray(squeeze, dtype=np.float64)
    if squeeze.shape != forces.shape:
        raise ParameterError(f'squeeze margins {squeeze.shape} must match the forces '
                             f'{forces.shape}')
    return forces, squeeze


def _held_margins(forces, grip_force, margin_force):
    """Return (k, s) float64: each sample's weight margin, 0 where it fails at ``grip_force``."""
    margin_force = grip_force if margin_force is None else margin_force
    return np.where(forces <= grip_force, sample_margins(forces, margin_force), 0.0)


def _log_terms(margins, saturation):
    """Return (k, s) float64: each sample's clip(log(margin) / log(S), 0, 1), S ``saturation``."""
    if not saturation > 1.0:
        raise ParameterError(f'saturation must be a margin > 1, got {saturation!r}')
    return np.minimum(np.log(np.maximum(margins, 1.0)) / math.log(saturation), 1.0)


def robust_margin_values(forces, epsilons, grip_force, margin_force=None):
    """
    Return (k,) float64: the ``robust_margin`` metric of grasps.

    ``p (1 + min(Q, S) / S) / 2 + w epsilon``: ``p`` the fraction of samples that hold
    (``forces <= grip_force``), ``Q`` their ``robust_margins`` against ``margin_force``
    (default ``grip_force``; with the grip force chosen per grasp, the gripper's nominal
    ``grip_force``, so that the margins do not all saturate against the large checked force),
    ``S`` ``ROBUST_MARGIN_SATURATION``, ``w`` ``ROBUST_MARGIN_EPSILON_WEIGHT``; ``forces``
    (k, s) newtons, ``epsilons`` (k,) (docs/holding.md, "A continuous robust quality").
    """
    forces = np.asarray(forces, dtype=np.float64)
    margin_force = grip_force if margin_force is None else margin_force
    margins = np.minimum(robust_margins(forces, margin_force), ROBUST_MARGIN_SATURATION)
    holding = (forces <= grip_force).mean(axis=1)
    return (holding * (1.0 + margins / ROBUST_MARGIN_SATURATION) / 2.0
            + ROBUST_MARGIN_EPSILON_WEIGHT * np.asarray(epsilons, dtype=np.float64))


def _sampled(grasps, value, missing, squeeze=False, dtype=np.float64):
    """
    Return (k,) ``dtype``: ``value(forces, margins, grasp)[0]`` of each grasp, else ``missing``.

    ``forces`` and ``margins``: the grasp's ``sample_grip_forces`` and
    ``sample_squeeze_margins`` as (1, s) rows (``margins`` None when it has none); ``missing``
    for a grasp without samples (or, ``squeeze`` True, without squeeze margins).
    """
    out = []
    for grasp in grasps:
        forces, margins = grasp.sample_grip_forces, grasp.sample_squeeze_margins
        if forces is None or (squeeze and margins is None):
            out.append(missing)
            continue
        out.append(value(np.reshape(forces, (1, -1)),
                         None if margins is None else np.reshape(margins, (1, -1)), grasp)[0])
    return np.array(out, dtype=dtype)


def _robust_margin_of(grasps, context):
    """
    Return (k,) float64: ``robust_margin_values`` at the selection's force, NaN: none.

    The samples hold at the checked force (``context.grip_force``); their margins are taken
    against the gripper's ``grip_force`` (the same force unless it is chosen per grasp).
    """
    return _sampled(grasps, lambda forces, _, grasp: robust_margin_values(
        forces, [grasp.epsilon], context.grip_force, context.gripper.grip_force), math.nan)


def _robust_log_margin_of(grasps, context):
    """
    Return (k,) float64: ``robust_log_margin_values`` at the selection's force, NaN: none.

    Forces as for ``_robust_margin_of``: samples hold at ``context.grip_force``, margins
    against the gripper's ``grip_force``.
    """
    return _sampled(grasps, lambda forces, _, __: robust_log_margin_values(
        forces, context.grip_force, context.gripper.grip_force), math.nan)


def _robust_squeeze_margin_of(grasps, context):
    """
    Return (k,) float64: ``robust_squeeze_margin_values`` at the selection's force, NaN: none.

    Forces as for ``_robust_margin_of``; the samples' squeeze margins
    (``Grasp.sample_squeeze_margins``).
    """
    return _sampled(grasps, lambda forces, margins, _: robust_squeeze_margin_values(
        forces, margins, context.grip_force, context.gripper.grip_force), math.nan,
        squeeze=True)


def _robust_squeeze_viable(grasps, context):
    """Return (k,) bool: some sample of each grasp holds (``squeeze_held_samples``)."""
    return _sampled(grasps, lambda forces, margins, _: [bool(np.any(squeeze_held_samples(
        forces, margins, context.grip_force, context.gripper.grip_force)))], True,
        squeeze=True, dtype=bool)


METRICS.register('robust_margin', Metric(
    'p (1 + min(Q, S) / S) / 2 + w epsilon: p the fraction of perturbed samples that hold, Q '
    f'their lower {ROBUST_MARGIN_QUANTILE:g} quantile of grip_force / min_grip_force (0 for a '
    f'failing sample), S = {ROBUST_MARGIN_SATURATION:g}, w = '
    f'{ROBUST_MARGIN_EPSILON_WEIGHT:g}; in [0, about 1]', '1',
    compute=_robust_margin_of, needs_robustness=True))
METRICS.register('robust_log_margin', Metric(
    "mean over the perturbed samples of clip(log(m) / log(S), 0, 1): m a sample's grip_force "
    f'/ min_grip_force (0 for a failing sample), S = {ROBUST_LOG_MARGIN_SATURATION:g}; in '
    '[0, 1]', '1', compute=_robust_log_margin_of, needs_robustness=True))
METRICS.register('robust_squeeze_margin', Metric(
    "robust_log_margin with each sample's margin the smaller of its weight margin and its "
    'squeeze margin (mu / tan of the angle between the line through the resultants of the '
    'pressed pads and their normals, where a first touch lies outside a friction cone, and at '
    f'most that of the nominal pose), plus {ROBUST_SQUEEZE_TIE_WEIGHT:g} robust_log_margin; '
    f'in [0, {1.0 + ROBUST_SQUEEZE_TIE_WEIGHT:g}]', '1',
    compute=_robust_squeeze_margin_of, needs_robustness=True, viable=_robust_squeeze_viable))


def stored_value(grasp, name, compute=True):
    """
    Return a grasp's value of the metric ``name`` (float; NaN when not evaluated).

    ``compute`` False: NaN for a value not computed yet (``Metric.cached``), no work done.
    """
    metric = METRICS[name]
    if not compute and metric.cached is not None:
        return float(metric.cached(grasp))
    if metric.attribute is not None:
        return float(getattr(grasp, metric.attribute))
    return float(grasp.metric_values.get(name, math.nan))


def metric_values(grasps, name):
    """Return the (k,) float64 values of the metric ``name`` kept on ``grasps``."""
    return np.array([stored_value(g, name) for g in grasps], dtype=np.float64)
