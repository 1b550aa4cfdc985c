"""
Results of the physics check: one trial, and the aggregate over the trials of one grasp.

Outcomes (``TrialResult.reason``, the ``REASON_*`` constants, in the order they are tested):

- ``'success'``: held; the object's pose relative to the hand changed less than the protocol's
  ``slip_distance`` and ``slip_angle`` from the end of closing to the end of the trial.
- ``'over_stroke'``: ``opening_width + 2 * clearance`` exceeds the gripper's stroke
  (``max_opening``), or a finger closed onto its joint limit while touching the object.
- ``'collision_at_start'``: the gripper already intersects the object at the pre-grasp pose.
- ``'pushed_away'``: the object moved more than ``push_distance`` / ``push_angle`` during the
  approach or the closing (the gripper shoved it instead of enclosing it).
- ``'no_contact'``: a pad never touched the object while closing.
- ``'dropped_lifting'``, ``'dropped_holding'``, ``'dropped_shaking'``: the object slid more
  than ``slip_distance`` relative to the hand in that phase (a falling object soon does).
- ``'rotated'``: still held at the end, but turned by more than ``slip_angle`` in the hand.
"""

import collections
import dataclasses

import numpy as np

REASON_SUCCESS = 'success'
REASON_OVER_STROKE = 'over_stroke'
REASON_COLLISION_AT_START = 'collision_at_start'
REASON_PUSHED_AWAY = 'pushed_away'
REASON_NO_CONTACT = 'no_contact'
REASON_DROPPED_LIFTING = 'dropped_lifting'
REASON_DROPPED_HOLDING = 'dropped_holding'
REASON_DROPPED_SHAKING = 'dropped_shaking'
REASON_ROTATED = 'rotated'

#: Every outcome, in the order of the module docstring.
REASONS = (REASON_SUCCESS, REASON_OVER_STROKE, REASON_COLLISION_AT_START, REASON_PUSHED_AWAY,
           REASON_NO_CONTACT, REASON_DROPPED_LIFTING, REASON_DROPPED_HOLDING,
           REASON_DROPPED_SHAKING, REASON_ROTATED)


@dataclasses.dataclass(frozen=True)
class TrialResult:
    """
    Outcome of one trial of the protocol.

    Attributes
    ----------
    success : bool
        Whether the object was held (``reason == 'success'``).
    reason : str
        One of ``REASONS``.
    slip_distance : float, metres
        Displacement, in the hand frame, of the object point that lay at the hand origin (the
        grasp centre) at the end of closing; measured at the end of the trial, or when it
        failed. NaN when the trial ended before closing.
    slip_angle : float, radians
        Rotation of the object relative to the hand over the same span (NaN likewise).
    sim_time : float, seconds
        Simulated time.
    wall_time : float, seconds
        Wall-clock time of the trial (model update and stepping).
    position_noise : (3,) float64, metres
        Offset added to the grasp position (mesh frame) in this trial.
    angle_noise : (3,) float64, radians
        Rotation vector (mesh frame) applied to the grasp orientation in this trial.
    phase : str
        Phase in which the trial ended (``'check'``, ``'approach'``, ``'close'``, ``'lift'``,
        ``'hold'``, ``'shake'``, ``'done'``).
    snapshot : (q,) float64 or None
        ``qpos`` of the MuJoCo model at the end of the hold (or at the end), for pictures.

    """

    success: bool
    reason: str
    slip_distance: float
    slip_angle: float
    sim_time: float
    wall_time: float
    position_noise: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    angle_noise: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    phase: str = 'done'
    snapshot: object = None

    def to_dict(self):
        """Return the JSON-safe fields (no snapshot; NaN as None)."""
        return {
            'success': bool(self.success),
            'reason': str(self.reason),
            'slip_distance': _number(self.slip_distance),
            'slip_angle': _number(self.slip_angle),
            'sim_time': _number(self.sim_time),
            'wall_time': _number(self.wall_time),
            'phase': str(self.phase),
            'position_noise': [_number(x) for x in self.position_noise],
            'angle_noise': [_number(x) for x in self.angle_noise],
        }


@dataclasses.dataclass(frozen=True)
class SimulationResult:
    """
    The trials of one grasp and their aggregate.

    Attributes
    ----------
    trials : tuple of TrialResult
        In the order run (trial 0 is the nominal pose, see ``Protocol``).
    grip_force : float, newtons
        Force per finger used (clipped to the gripper's ``max_grip_force``).
    friction : float
        Pad friction coefficient used.
    torsional_length : float, metres
        Torsional length scale e_n used (MuJoCo's torsional coefficient is friction * e_n);
        NaN for the grid pad, which has none.
    pad_stiffness : float, N/m
        Normal contact stiffness of a pad used in MuJoCo (Winkler modulus times pad area,
        capped for stability; see ``model.pad_contact_parameters``).
    mass : float, kg
        Object mass.
    warnings : tuple of str
        Fallbacks used (open mesh, clipped force, capped stiffness).
    pad_model : str
        The pad model simulated (``Protocol.pad_model``).

    """

    trials: tuple
    grip_force: float
    friction: float
    torsional_length: float
    pad_stiffness: float
    mass: float
    warnings: tuple = ()
    pad_model: str = 'ellipsoid'

    @property
    def success_rate(self):
        """Return the fraction of successful trials, in [0, 1]."""
        if not self.trials:
            return float('nan')
        return sum(1 for trial in self.trials if trial.success) / len(self.trials)

    @property
    def reasons(self):
        """Return a ``collections.Counter`` of the trials' reasons."""
        return collections.Counter(trial.reason for trial in self.trials)

    @property
    def success(self):
        """Return whether every trial succeeded."""
        return bool(self.trials) and all(trial.success for trial in self.trials)

    @property
    def mean_slip_distance(self):
        """Return the mean slip distance of the trials that got past closing, metres."""
        values = [t.slip_distance for t in self.trials if np.isfinite(t.slip_distance)]
        return float(np.mean(values)) if values else float('nan')

    @property
    def mean_slip_angle(self):
        """Return the mean slip angle of the trials that got past closing, radians."""
        values = [t.slip_angle for t in self.trials if np.isfinite(t.slip_angle)]
        return float(np.mean(values)) if values else float('nan')

    @property
    def wall_time(self):
        """Return the summed wall time of the trials, seconds."""
        return float(sum(t.wall_time for t in self.trials))

    def to_dict(self):
        """Return a JSON-safe dict (NaN as None)."""
        return {
            'success_rate': _number(self.success_rate),
            'reasons': dict(sorted(self.reasons.items())),
            'mean_slip_distance': _number(self.mean_slip_distance),
            'mean_slip_angle': _number(self.mean_slip_angle),
            'grip_force': _number(self.grip_force),
            'friction': _number(self.friction),
            'torsional_length': _number(self.torsional_length),
            'pad_stiffness': _number(self.pad_stiffness),
            'pad_model': self.pad_model,
            'mass': _number(self.mass),
            'wall_time': _number(self.wall_time),
            'warnings': list(self.warnings),
            'trials': [trial.to_dict() for trial in self.trials],
        }


def _number(value):
    value = float(value)
    return value if np.isfinite(value) else None
