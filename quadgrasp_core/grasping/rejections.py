"""
Why a candidate grasp was rejected: the one list behind counts, service fields and messages.

``Rejection`` names every built-in reason (in the order of the .srv); its values are the keys
of ``PlanResult.counts`` and the ``rejected_*`` counters of ``PlanGrasps.srv`` and the CLI's
JSON (a test checks the .srv against it). ``POSE_CHECKS`` (``PoseCheck``) and ``CHECKS``
(``Check``) are the ordered registries of the candidate and the selection stage's checks; a
registered check may name a new count key, which then appears in
``count_keys()``, the counts and the verdicts. The explanations of an empty plan are shared by
the node's response message and the CLI; ``success_message`` is the message of a plan with
grasps (planned now or read from the grasp database).
"""

import collections
import dataclasses
import enum

from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.registry import Registry


class Rejection(str, enum.Enum):
    """A reason a candidate is rejected; the value is its count key."""

    OPENING = 'rejected_opening'
    COLLISION = 'rejected_collision'
    OFF_SURFACE = 'rejected_off_surface'
    CURVATURE = 'rejected_curvature'
    QUALITY = 'rejected_quality'
    STROKE = 'rejected_stroke'
    PATH = 'rejected_path'
    SUPPORT = 'rejected_support'
    APPROACH = 'rejected_approach'
    GRIP_FORCE = 'rejected_grip_force'
    OBSTACLE = 'rejected_obstacle'

    @property
    def words(self):
        """Return the reason in words, for messages (``'off surface'``)."""
        return _words(self.value)

    @property
    def description(self):
        """Return what the reason means (the comment of its .srv counter)."""
        return DESCRIPTIONS[self]


#: What each rejection means (also the comments of the .srv counters).
DESCRIPTIONS = {
    Rejection.OPENING: "opening needed outside the gripper's range",
    Rejection.OFF_SURFACE: 'a pad centre does not land on the target surface',
    Rejection.COLLISION: 'finger, pad or palm collides with the object',
    Rejection.CURVATURE: 'target surface sharper than the curvature threshold at the contact',
    Rejection.QUALITY: 'not force closure or quality below min_quality',
    Rejection.STROKE: 'no room to open: width + 2 x pregrasp_clearance exceeds max_opening',
    Rejection.PATH: 'the open gripper hits the object on its approach from the standoff',
    Rejection.SUPPORT: 'a gripper part comes within support_clearance of the support plane',
    Rejection.APPROACH: 'the approach axis lies outside the requested approach cone',
    Rejection.GRIP_FORCE: ("holding the weight needs more than the gripper's grip_force over "
                           'the safety factor'),
    Rejection.OBSTACLE: 'a gripper part meets an obstacle at the grasp or along its approach',
}

#: Keys of ``PlanResult.counts``: surfaces and candidates, every rejection, the grasps dropped
#: as duplicates (half-turn twins and non-maximum suppression), then ``feasible`` (the grasps
#: that passed every check, before the ``max_grasps`` cut).
COUNT_KEYS = (('surfaces_found', 'surfaces_graspable', 'candidates_generated')
              + tuple(reason.value for reason in Rejection) + ('suppressed', 'feasible'))

# What a user can change for each kind of rejection (the hint of no_grasp_explanation).
_HINTS = {
    Rejection.OPENING: 'use a gripper with a larger max_opening (now {max_opening:g} m)',
    Rejection.OFF_SURFACE: 'check that the mesh is in metres and closed around the object',
    Rejection.COLLISION: 'use a gripper with longer fingers or a smaller palm',
    Rejection.CURVATURE: 'raise max_curvature (now {max_curvature:g} 1/m)',
    Rejection.QUALITY: 'lower min_quality (now {min_quality:g})',
    Rejection.STROKE: 'use a gripper with a larger max_opening (now {max_opening:g} m)',
    Rejection.PATH: 'allow other approach directions or a shorter standoff',
    Rejection.SUPPORT: 'check the support plane (normal into free space, in the header frame)',
    Rejection.APPROACH: 'widen max_approach_angle or drop approach_direction',
    Rejection.GRIP_FORCE: ('raise grip_force (up to max_grip_force), use auto_grip_force, '
                           'or check the mass'),
    Rejection.OBSTACLE: 'move the obstacles away from the object or check their poses',
}


@dataclasses.dataclass(frozen=True)
class Check:
    """
    One check of the selection stage (request frame), registered in ``CHECKS``.

    Attributes
    ----------
    key : str
        The count key of the grasps it rejects: a ``Rejection`` value or a new
        ``'rejected_*'`` key.
    run : callable
        ``run(grasps, context) -> (grasps, bad)``: the grasps (copies annotated with what the
        check measured, or the same) and a (k,) bool mask of those it rejects (``context``:
        ``ranking.SelectionContext``).
    description : str
        What a rejection means (built-ins: ``DESCRIPTIONS``).
    hint : str
        What a user can change when it rejects the most (built-ins: ``_HINTS``).

    """

    key: str
    run: object
    description: str = ''
    hint: str = ''

    # Whether the count key may be '' (a check that returns built-in ``Rejection`` values).
    EMPTY_KEY = False

    def __post_init__(self):
        """Check the key and the function."""
        if not isinstance(self.key, str) or not (self.key.startswith('rejected_') or (
                self.EMPTY_KEY and self.key == '')):
            raise ParameterError(f"a check's count key must start with 'rejected_', got "
                                 f'{self.key!r}')
        if not callable(self.run):
            raise ParameterError(f"a check's run must be callable, got {self.run!r}")


#: The selection stage's checks, in the order they run (``ranking`` registers the built-ins).
CHECKS = Registry('selection check')


@dataclasses.dataclass(frozen=True)
class PoseCheck(Check):
    """
    One check of the candidate stage (object frame), registered in ``POSE_CHECKS``.

    The fields of ``Check``, with ``run(poses, i) -> Rejection, count key or None`` on the
    closed pads of pose ``i`` (``poses``: ``candidates.poses.PoseView``; None passes it on) and
    ``key`` '' for a check that returns only built-in ``Rejection`` values; and ``rows``,
    optional: ``rows(poses, rows) -> list`` of ``run``'s answers for the poses ``rows``
    ((m,) int64) in one call (None: ``evaluate_poses`` calls ``run`` pose by pose).
    """

    rows: object = None

    EMPTY_KEY = True

    def __post_init__(self):
        """Check the key and the functions."""
        super().__post_init__()
        if self.rows is not None and not callable(self.rows):
            raise ParameterError(f"a pose check's rows must be callable or None, got "
                                 f'{self.rows!r}')


#: The candidate stage's checks of one closed pose, in order: the first that rejects a pose
#: gives its count (``candidates.poses`` registers the built-ins).
POSE_CHECKS = Registry('pose check')


def reason_key(reason):
    """Return the count key of a rejection: a ``Rejection``'s value, or a check's own key."""
    return reason.value if isinstance(reason, Rejection) else str(reason)


def reason_keys():
    """Return the count keys of every rejection: the ``Rejection`` values, then new ones."""
    built_in = tuple(reason.value for reason in Rejection)
    keys = [POSE_CHECKS[name].key for name in POSE_CHECKS] + [CHECKS[name].key for name in CHECKS]
    return built_in + tuple(dict.fromkeys(key for key in keys if key and key not in built_in))


def count_keys():
    """Return ``COUNT_KEYS`` with the new count keys of registered checks before ``suppressed``."""
    extra = reason_keys()[len(Rejection):]
    return COUNT_KEYS[:-2] + extra + COUNT_KEYS[-2:]


def empty_counts():
    """Return a dict of every ``count_keys()`` entry at 0."""
    return dict.fromkeys(count_keys(), 0)


def _words(key):
    return key[len('rejected_'):].replace('_', ' ')


def _hint(key):
    """Return the hint template of a count key (built-in or of a registered check)."""
    try:
        return _HINTS[Rejection(key)]
    except ValueError:
        checks = [CHECKS[name] for name in CHECKS] + [POSE_CHECKS[name] for name in POSE_CHECKS]
        return next((check.hint for check in checks if check.key == key), '')


def success_message(n_grasps, counts, warning=''):
    """
    Return the message of a plan with grasps: 'N grasps on G graspable of S surfaces'.

    ``counts`` is ``PlanResult.counts`` (a missing surface count reads 0); a non-empty
    ``warning`` (``PlanResult.warning``) is appended after '; warning: '.
    """
    message = (f'{n_grasps} grasps on {counts.get("surfaces_graspable", 0)} graspable of '
               f'{counts.get("surfaces_found", 0)} surfaces')
    if warning:
        message += f'; warning: {warning}'
    return message


def no_surface_explanation(regions, surface_types, max_curvature):
    """
    Return why no region was graspable and what to change.

    ``regions``: the decomposition's regions; ``surface_types``: the requested SurfaceType
    values or None (all); ``max_curvature``: the threshold in 1/m.
    """
    found = collections.Counter(SurfaceType(int(r.surface_type)).name.lower() for r in regions)
    found_text = ', '.join(f'{count} {name}' for name, count in sorted(found.items()))
    wanted = (' of the requested types ' + ', '.join(
        SurfaceType(int(t)).name.lower() for t in sorted(surface_types))) if surface_types else ''
    return (f'no graspable surface{wanted}: the decomposition found {len(regions)} regions '
            f'({found_text or "none"}); convex ellipsoids, elliptic cylinders, planes and '
            'nearly flat or locally convex patches of other types are graspable. Request other '
            f'surface types, raise max_curvature (now {max_curvature:g} 1/m), or check that '
            'the mesh is in metres')


def no_grasp_explanation(counts, max_opening, max_curvature, min_quality):
    """
    Return where the candidates were rejected and what to change for the largest count.

    ``counts``: ``PlanResult.counts``; the gripper's ``max_opening`` (m), ``max_curvature``
    (1/m) and ``min_quality`` name the values now in use.
    """
    keys = reason_keys()
    rejected = ', '.join(f'{counts.get(key, 0)} {_words(key)}' for key in keys)
    ranked = sorted(keys, key=lambda key: -counts.get(key, 0))
    hints = [_hint(key).format(max_opening=max_opening, max_curvature=max_curvature,
                               min_quality=min_quality)
             for key in ranked[:2] if counts.get(key, 0) > 0 and _hint(key)]
    advice = '; to get grasps, ' + ' or '.join(hints) if hints else ''
    return (f'none of {counts.get("candidates_generated", 0)} candidate grasps is feasible '
            f'(rejected: {rejected}){advice}')
