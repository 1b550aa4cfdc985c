"""
Why a candidate grasp was rejected: the one list behind counts, service fields and messages.

``Rejection`` names every reason the planner drops a candidate (in the order of the .srv).
Its values are the keys of ``PlanResult.counts`` and the names of the ``rejected_*`` counters of
``PlanGrasps.srv`` and of the CLI's JSON (a test checks the .srv against it). The two
explanations of an empty plan (``no_surface_explanation``, ``no_grasp_explanation``) are shared
by the node's response message and the CLI; ``success_message`` is the message of a plan with
grasps (planned now or read from the grasp database).
"""

import collections
import enum

from quadgrasp_core.decomposition.surfaces import SurfaceType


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
        return self.value[len('rejected_'):].replace('_', ' ')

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
    Rejection.GRIP_FORCE: "holding the weight needs more than the gripper's grip_force",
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
    Rejection.GRIP_FORCE: 'raise grip_force (up to max_grip_force) or check the mass',
    Rejection.OBSTACLE: 'move the obstacles away from the object or check their poses',
}


def empty_counts():
    """Return a dict of every ``COUNT_KEYS`` entry at 0."""
    return dict.fromkeys(COUNT_KEYS, 0)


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
    rejected = ', '.join(f'{counts.get(reason.value, 0)} {reason.words}' for reason in Rejection)
    ranked = sorted(Rejection, key=lambda reason: -counts.get(reason.value, 0))
    hints = [_HINTS[reason].format(max_opening=max_opening, max_curvature=max_curvature,
                                   min_quality=min_quality)
             for reason in ranked[:2] if counts.get(reason.value, 0) > 0]
    advice = '; to get grasps, ' + ' or '.join(hints) if hints else ''
    return (f'none of {counts.get("candidates_generated", 0)} candidate grasps is feasible '
            f'(rejected: {rejected}){advice}')
