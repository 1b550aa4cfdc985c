"""
One pose evaluation: close a gripper's pads on an object, check the pose, press the pads.

``evaluate_poses`` is the sequence shared by the candidate stage (``planner``) and the
robustness samples (``robustness``): the nominal-opening check, closing both pads on the mesh
(the grasp re-centred between them, ``ObjectGeometry.close_pads``), the per-pose checks of
``POSE_CHECKS`` in order (the built-ins in ``pose_checks``; the first failing one is the
pose's ``Rejection``), the pad frames at first touch and the contact patches of both pads of
the poses that pass (``pad_contacts.pose_contacts``). The callers differ per pose
(``PoseFlags``, from the postures) and per call (``PoseOptions``). The checks and the path
argument:
docs/executable_grasps.md ("One pose evaluation", "Approach path").
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core.errors import check_deadline, ParameterError
# Imported for its registration of the built-in checks in POSE_CHECKS.
from quadgrasp_core.grasping.candidates import pose_checks  # noqa: F401
from quadgrasp_core.grasping.candidates.pad_contacts import pose_contacts, PoseContacts
from quadgrasp_core.grasping.rejections import POSE_CHECKS, Rejection
from quadgrasp_core.mechanics.contact import DEFAULT_MESH_RESOLUTION

# Resolution of the pad placement keys (``pad_key``), metres and unit vector components: far
# below any geometric difference of two distinct placements, above the round-off of one
# placement computed along two paths.
PAD_KEY_STEP = 1e-12
CONTACT_MODELS = ('mesh', 'analytic')


@dataclasses.dataclass(frozen=True, eq=False)
class PoseFlags:
    """
    What the candidate stage asks of each pose (``postures.Posture``'s flags), n poses.

    Attributes
    ----------
    surface_id : (n,) int64
        Target region (-1: none).
    nominal_opening : (n,) float64, metres
        Opening the quadric predicts (NaN: none); checked before the pads are closed.
    both_pads_on_target, edge_contact, any_region : (n,) bool
        As ``postures.Posture``: both pads (else the pad at -y) must land on the target; a pad
        may touch with part of its face (its centre ray may miss); the pads may land anywhere.
    closing_reach : (n,) float64, metres
        Where the pads start along the closing axis (NaN: outside the whole mesh).

    """

    surface_id: np.ndarray
    nominal_opening: np.ndarray
    both_pads_on_target: np.ndarray
    edge_contact: np.ndarray
    any_region: np.ndarray
    closing_reach: np.ndarray

    @classmethod
    def of_postures(cls, postures):
        """Return the flags of a sequence of ``postures.Posture``."""
        def nan_none(value):
            return math.nan if value is None else value
        return cls(
            surface_id=np.array([p.surface_id for p in postures], dtype=np.int64),
            nominal_opening=np.array([nan_none(p.nominal_opening) for p in postures],
                                     dtype=np.float64),
            both_pads_on_target=np.array([p.both_pads_on_target for p in postures], dtype=bool),
            edge_contact=np.array([p.edge_contact for p in postures], dtype=bool),
            any_region=np.array([p.any_region for p in postures], dtype=bool),
            closing_reach=np.array([nan_none(p.closing_reach) for p in postures],
                                   dtype=np.float64))

    @classmethod
    def joined(cls, parts):
        """Return the flags of the poses of ``parts`` (a sequence of PoseFlags), in order."""
        if not parts:
            return cls.free(0)
        return cls(**{field.name: np.concatenate([getattr(part, field.name) for part in parts])
                      for field in dataclasses.fields(cls)})

    @classmethod
    def free(cls, n):
        """Return the flags of ``n`` poses on no target: pads anywhere, any part of a pad."""
        return cls(surface_id=np.full(n, -1, dtype=np.int64),
                   nominal_opening=np.full(n, np.nan), both_pads_on_target=np.zeros(n, bool),
                   edge_contact=np.ones(n, bool), any_region=np.ones(n, bool),
                   closing_reach=np.full(n, np.nan))


@dataclasses.dataclass(frozen=True)
class PoseOptions:
    """
    How the poses of one call are checked and their pads pressed.

    ``contact_model``: ``'mesh'`` or ``'analytic'`` (the region's quadric, the mesh where it
    does not apply), at ``resolution`` cells per pad (mesh); ``patch_objects``: True for
    ``ContactPatch`` pairs computed once per pad placement (``PadFrames.key``), False for the
    mesh patches as arrays only; ``e_n_model``: ``'stress'`` or ``'ciocarlie'``; ``stroke``:
    check the stroke margin; ``path_standoff`` (metres): check the approach path from there
    (None: no path check); ``max_curvature`` (1/m): the target check's threshold;
    ``clearance`` (metres, None: the indentation depth): the pad layer left out of the
    fingers' collision boxes; ``approach_length`` (metres, None: the mesh diagonal): the palm's
    corridor; ``skip_unusable``: cast the pad centre rays first (``close_pads``); ``squeeze``:
    reject a pose whose pads cannot squeeze the object in place (``squeeze.squeeze_rejection``;
    off by default, see docs/holding.md); ``contact_force`` (newtons, None: the fixed
    ``indentation_depth``): press each pad only until it carries this force
    (``PlanParams.contact_force``, docs/contact_model.md "Depth from the grip force");
    ``support`` (``scene.SupportPlane``, None: no check): reject a pose whose gripper comes
    within ``support_clearance`` of the plane over its motion (from ``path_standoff``, 0 when
    None), before its pads are pressed: the selection's support check, made early.
    """

    contact_model: str = 'mesh'
    resolution: tuple = DEFAULT_MESH_RESOLUTION
    patch_objects: bool = True
    e_n_model: str = 'stress'
    stroke: bool = True
    path_standoff: object = None
    max_curvature: float = math.inf
    clearance: object = None
    approach_length: object = None
    skip_unusable: bool = False
    squeeze: bool = False
    contact_force: object = None
    support: object = None

    def __post_init__(self):
        """Check the contact model choice."""
        if self.contact_model not in CONTACT_MODELS:
            raise ParameterError(f'contact_model must be one of {CONTACT_MODELS}, got '
                                 f'{self.contact_model!r}')
        if self.contact_model == 'analytic' and not self.patch_objects:
            raise ParameterError('the analytic contact model gives ContactPatch objects: '
                                 'set patch_objects=True')


@dataclasses.dataclass(frozen=True, eq=False)
class ClosedPads:
    """
    The pads of n poses closed on the mesh (``ObjectGeometry.close_pads``; pad at -y first).

    Attributes
    ----------
    width : (n,) float64, metres
        Touch width (NaN unless both pads touch).
    position : (n, 3) float64, metres
        Grasp centre re-centred midway between the touching pad faces.
    offset : (n, 2) float64, metres
        Each pad face's y coordinate at first touch (NaN: no ray hits).
    center_gap : (n, 2) float64, metres
        How much further the pad centre ray travels than the first touching ray (inf: miss).
    touch_face, center_face : (n, 2) int64
        Faces hit by the first touching ray and by the pad centre ray (-1: none).
    touch_point : (n, 2, 3) float64, metres
        Where the first touching ray hits (NaN: none).

    """

    width: np.ndarray
    position: np.ndarray
    offset: np.ndarray
    center_gap: np.ndarray
    touch_face: np.ndarray
    center_face: np.ndarray
    touch_point: np.ndarray

    @classmethod
    def scattered(cls, arrays, rows, n, positions):
        """Return the ``close_pads`` arrays of poses ``rows`` (None: no pose) over ``n`` poses."""
        if arrays is not None and len(rows) == n:
            return cls(**{f.name: arrays[f.name] for f in dataclasses.fields(cls)})
        values = {'position': np.array(positions, dtype=np.float64)}
        for name, shape, value in _UNCLOSED:
            values[name] = np.full((n,) + shape, value)
        if arrays is not None:
            for name, out in values.items():
                out[rows] = arrays[name]
        return cls(**values)


# The ``ClosedPads`` arrays of a pose whose pads were not closed: (name, shape, value).
_UNCLOSED = (('width', (), np.nan), ('offset', (2,), np.nan), ('center_gap', (2,), np.inf),
             ('touch_face', (2,), -1), ('center_face', (2,), -1),
             ('touch_point', (2, 3), np.nan))


@dataclasses.dataclass(frozen=True, eq=False)
class PadFrames:
    """
    Both pads' faces at first touch, n poses (pad at -y first).

    Attributes
    ----------
    centres : (n, 2, 3) float64, metres
        Pad face centres.
    normals : (n, 2, 3) float64, unit
        Pad normals, into the object.
    xs : (n, 2, 3) float64, unit
        Pad width axes (gripper x).
    points : (n, 2, 3) float64, metres
        Where the pad centre rays hit the mesh (a pad whose centre ray misses: where it first
        touches).

    """

    centres: np.ndarray
    normals: np.ndarray
    xs: np.ndarray
    points: np.ndarray

    @classmethod
    def of(cls, closed, rotations):
        """Return the pad frames of closed pads and their poses' rotations (n, 3, 3)."""
        width = closed.width
        position = closed.position
        x_axis, y_axis = rotations[:, :, 0], rotations[:, :, 1]
        half = (0.5 * width)[:, None]
        gaps = closed.center_gap
        missed = ~np.isfinite(gaps)
        gaps = np.where(missed, 0.0, gaps)
        points = np.stack([position + (-0.5 * width + gaps[:, 0])[:, None] * y_axis,
                           position + (0.5 * width - gaps[:, 1])[:, None] * y_axis], axis=1)
        points[missed] = closed.touch_point[missed]
        return cls(centres=np.stack([position - half * y_axis, position + half * y_axis], axis=1),
                   normals=np.stack([y_axis, -y_axis], axis=1),
                   xs=np.stack([x_axis, x_axis], axis=1), points=points)

    def key(self, i):
        """
        Return a hashable key of pose ``i``'s pad placement.

        Pad centres, normals and centre hits rounded to ``PAD_KEY_STEP``, the x axes up to
        their sign: two poses with one key press the same pad rectangles on the same spots (a
        posture and its half-turn twin approaching from the opposite side).
        """
        return self.keys([i])[0]

    def keys(self, rows):
        """Return the ``key`` of each pose of ``rows`` (a sequence of int), as a list."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        xs = np.array(self.xs[rows], dtype=np.float64)
        # Each x axis with its largest component (the first of equal ones) positive.
        largest = np.take_along_axis(xs, np.argmax(np.abs(xs), axis=2)[..., None], axis=2)
        xs = np.where(largest < 0.0, -xs, xs)
        points = self.points[rows].reshape(-1, 6)
        values = np.concatenate([self.centres[rows].reshape(-1, 6),
                                 self.normals[rows].reshape(-1, 6), xs.reshape(-1, 6),
                                 np.nan_to_num(points, nan=0.0, posinf=0.0, neginf=0.0)],
                                axis=1)
        steps = np.round(values / PAD_KEY_STEP).astype(np.int64).tolist()
        finite = np.isfinite(points).tolist()
        return [(tuple(step), tuple(hit)) for step, hit in zip(steps, finite)]


@dataclasses.dataclass(frozen=True, eq=False)
class PoseEvaluation:
    """
    The outcome of ``evaluate_poses`` for n poses.

    Attributes
    ----------
    closed : ClosedPads
        The pads closed on the mesh (NaN / -1 where ``pads_closed`` is False).
    pads_closed : (n,) bool
        False where the nominal opening already rejected the pose.
    frames : PadFrames
        Pad faces at first touch.
    rejections : tuple of (Rejection or None)
        Per pose the first failing check (None: passed every check; its contacts follow).
    collision : tuple of str
        Per pose the gripper part that meets the mesh at the grasp pose ('' : none or not
        checked).
    contacts : PoseContacts
        The patches of the poses that passed every check.
    contact_seconds : float
        Time spent on the contact patches, seconds (the rest is closing and checks).

    """

    closed: ClosedPads
    pads_closed: np.ndarray
    frames: PadFrames
    rejections: tuple
    collision: tuple
    contacts: PoseContacts
    contact_seconds: float = 0.0

    @property
    def passed(self):
        """Return (n,) bool: the poses that pass every check and whose pads both hold."""
        passed = np.zeros(len(self.rejections), dtype=bool)
        passed[self.contacts.rows[self.contacts.usable]] = True
        return passed


@dataclasses.dataclass(frozen=True, eq=False)
class PoseView:
    """What the per-pose checks read (one call of ``evaluate_poses``, and its deadline)."""

    graspable: object
    gripper: object
    options: PoseOptions
    flags: PoseFlags
    closed: ClosedPads
    frames: PadFrames
    rotations: np.ndarray
    labels: np.ndarray
    collision: list
    deadline: object = None


def evaluate_poses(graspable, gripper, positions, rotations, *, flags=None, options=None,
                   deadline=None):
    """
    Close the pads of gripper poses on an object, check each pose and press its pads.

    Parameters
    ----------
    graspable : objects.GraspableObject
        The object (its ``geometry``, ``mesh_contact``, ``regions`` and ``face_labels``).
    gripper : gripper.Gripper
        The gripper.
    positions : (n, 3) float64, metres
        Nominal grasp centres in the mesh frame.
    rotations : (n, 3, 3) float64
        Columns gripper x, y (closing), z (approach) in the mesh frame.
    flags : PoseFlags, optional
        Per-pose targets (None: ``PoseFlags.free``, no target checks).
    options : PoseOptions, optional
        The call's options (None: ``PoseOptions()``).
    deadline : float or object with ``check(stage)``, optional
        Checked between stages and poses (``errors.check_deadline``).

    Returns
    -------
    PoseEvaluation

    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    n = len(positions)
    if len(rotations) != n:
        raise ParameterError(f'{n} positions but {len(rotations)} rotations')
    flags = PoseFlags.free(n) if flags is None else flags
    if any(len(getattr(flags, f.name)) != n for f in dataclasses.fields(flags)):
        raise ParameterError(f'the pose flags must hold one value per pose ({n})')
    options = PoseOptions() if options is None else options
    d = gripper.indentation_depth
    nominal = flags.nominal_opening
    with np.errstate(invalid='ignore'):
        too_wide = (nominal > gripper.max_opening) | (nominal - 2.0 * d < gripper.min_opening)
    rows = np.flatnonzero(~too_wide)
    arrays = graspable.geometry.close_pads(
        gripper, positions[rows], rotations[rows], deadline=deadline,
        skip_unusable=options.skip_unusable, edge_contact=flags.edge_contact[rows],
        reaches=flags.closing_reach[rows]) if len(rows) else None
    check_deadline(deadline, 'closing the pads on the mesh')
    closed = ClosedPads.scattered(arrays, rows, n, positions)
    frames = PadFrames.of(closed, rotations)
    poses = PoseView(graspable, gripper, options, flags, closed, frames, rotations,
                     np.asarray(graspable.face_labels, dtype=np.int64), [''] * n, deadline)
    rejections = [Rejection.OPENING] * n
    passing = _check_poses(poses, rows, rejections)
    start = time.perf_counter()
    contacts = pose_contacts(poses, passing, deadline)
    return PoseEvaluation(closed=closed, pads_closed=~too_wide, frames=frames,
                          rejections=tuple(rejections), collision=tuple(poses.collision),
                          contacts=contacts, contact_seconds=time.perf_counter() - start)


def _check_poses(poses, rows, rejections):
    """
    Run the ``POSE_CHECKS`` on the poses ``rows``, in order, each on the poses still passing.

    Sets ``rejections[i]`` of each pose to its first failing check's reason (None: it passed
    every one) and returns the poses that passed, (m,) int64 ascending: the outcome of
    running every check on one pose after the other (a check decides each pose alone).
    """
    pending = np.asarray(rows, dtype=np.int64)
    for i in pending.tolist():
        rejections[i] = None
    for name in POSE_CHECKS:
        if not len(pending):
            break
        check = POSE_CHECKS[name]
        check_deadline(poses.deadline, 'collision checking')
        if check.rows is not None:
            reasons = check.rows(poses, pending)
        else:
            reasons = []
            for i in pending.tolist():
                check_deadline(poses.deadline, 'collision checking')
                reasons.append(check.run(poses, i))
        kept = []
        for i, reason in zip(pending.tolist(), reasons):
            if reason is None:
                kept.append(i)
            else:
                rejections[i] = reason
        pending = np.array(kept, dtype=np.int64)
    return pending
