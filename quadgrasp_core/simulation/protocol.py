"""
The trial protocol of the physics check: approach, close, lift, hold, shake, measure.

``run_trial`` runs one trial with the parameters of ``Protocol`` (simulated seconds, SI
units): pre-grasp at ``standoff``, approach, close at the grip force, gravity on and lift,
hold, shake, measure; success is judged relative to the hand (``results.py``). Trial 0 runs
the grasp as given, later trials add seeded pose noise (``numpy.random.default_rng(seed)`` in
trial order), so a fixed seed gives identical results. Steps, defaults and failure codes:
``docs/simulation.md``, "The protocol" and "Success and failure".
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.simulation import results
from quadgrasp_core.simulation.model import DEFAULT_PAD_GRID, MAX_PAD_GRID_POINTS
from quadgrasp_core.simulation.model import PAD_MODELS
from quadgrasp_core.simulation.rotations import euler_xyz
from quadgrasp_core.simulation.rotations import quaternion_wxyz
from quadgrasp_core.simulation.rotations import rotation_angle
from quadgrasp_core.simulation.rotations import rotation_matrix

#: Named gravity directions (unit vectors in the mesh/world frame).
GRAVITY_DIRECTIONS = {
    '-x': (-1.0, 0.0, 0.0), '+x': (1.0, 0.0, 0.0), '-y': (0.0, -1.0, 0.0),
    '+y': (0.0, 1.0, 0.0), '-z': (0.0, 0.0, -1.0), '+z': (0.0, 0.0, 1.0),
}
#: Standard gravity, m/s^2.
STANDARD_GRAVITY = 9.81
# Metres of slack when a finger-box contact is tested against the finger's inner face (MuJoCo
# places box contacts on the face or edge within round-off).
FACE_TOLERANCE = 1e-4


@dataclasses.dataclass(frozen=True)
class Protocol:
    """
    Parameters of one trial (SI units; see the module docstring for the sequence).

    Attributes
    ----------
    standoff : float or None, metres
        Back-off of the pre-grasp pose along -z; None: the gripper's ``finger_depth``.
    clearance : float, metres
        Extra opening on each side at the pre-grasp pose.
    pre_grasp_opening : str
        ``'clearance'``: open at ``opening_width + 2 * clearance`` (``'over_stroke'`` beyond
        ``max_opening``); ``'max'``: open at ``max_opening`` (``'over_stroke'`` only for an
        ``opening_width`` beyond it).
    approach_speed : float, m/s
        Mean approach speed.
    close_timeout : float, s
        Longest closing phase.
    settle_time : float, s
        Stillness needed to end closing, and the pause after gravity is switched on.
    gravity : str or (3,) float64
        Direction of gravity (unit vector or a name of ``GRAVITY_DIRECTIONS``).
    gravity_magnitude : float, m/s^2
        Magnitude of gravity.
    lift_height : float, metres
        Lift distance against gravity.
    lift_time : float, s
        Duration of the lift.
    hold_time : float, s
        Duration of the hold.
    shake_amplitude : float, metres
        Amplitude of the translational shake along the gravity axis (0: none).
    shake_angle : float, radians
        Amplitude of the rotational shake (0: none).
    shake_frequency : float, Hz
        Shake frequency.
    shake_cycles : int
        Number of shake periods (0: no shaking phase).
    slip_distance : float, metres
        Largest slip of the grasp centre in the hand for success (and the drop threshold).
    slip_angle : float, radians
        Largest rotation of the object in the hand for success.
    push_distance : float, metres
        Largest displacement of the object (centre of mass) during approach and closing.
    push_angle : float, radians
        Largest rotation of the object during approach and closing.
    position_noise : float, metres
        Standard deviation of the per-axis position noise of trials 1, 2, ...
    angle_noise : float, radians
        Standard deviation of the per-axis rotation-vector noise of trials 1, 2, ...
    timestep : float, s
        MuJoCo timestep.
    control_period : float, s
        How often the hand targets are updated and the state is checked.
    pad_model : str
        ``'ellipsoid'``: each pad one soft-finger contact whose torsional friction is mu times
        the given torsional length; ``'grid'``: each pad ``pad_grid`` sliding-friction points
        over its footprint, torsion from their force distribution (``model.build_mjcf``).
    pad_grid : (2,) int
        Points of a grid pad across (gripper x) and along (gripper z) it, each in [1, 50],
        at most ``model.MAX_PAD_GRID_POINTS`` (400) in all.

    """

    standoff: float = None
    clearance: float = 0.005
    pre_grasp_opening: str = 'clearance'
    approach_speed: float = 0.2
    close_timeout: float = 1.0
    settle_time: float = 0.1
    gravity: object = '-z'
    gravity_magnitude: float = STANDARD_GRAVITY
    lift_height: float = 0.10
    lift_time: float = 1.0
    hold_time: float = 1.0
    shake_amplitude: float = 0.025
    shake_angle: float = math.radians(5.0)
    shake_frequency: float = 2.0
    shake_cycles: int = 2
    slip_distance: float = 0.010
    slip_angle: float = math.radians(10.0)
    push_distance: float = 0.020
    push_angle: float = math.radians(20.0)
    position_noise: float = 0.002
    angle_noise: float = math.radians(2.0)
    timestep: float = 0.001
    control_period: float = 0.004
    pad_model: str = 'ellipsoid'
    pad_grid: tuple = DEFAULT_PAD_GRID

    def __post_init__(self):
        """Check every value; raise ``ParameterError`` naming it."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name in ('gravity', 'standoff', 'shake_cycles', 'pre_grasp_opening',
                              'pad_model', 'pad_grid'):
                continue
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value < 0.0):
                raise ParameterError(f'protocol {field.name} must be a finite number >= 0, '
                                     f'got {value!r}')
        if self.standoff is not None and not (isinstance(self.standoff, (int, float))
                                              and 0.0 <= self.standoff < 1.0):
            raise ParameterError(f'protocol standoff must be None or in [0, 1) m, got '
                                 f'{self.standoff!r}')
        if isinstance(self.shake_cycles, bool) or not isinstance(self.shake_cycles, int) \
                or self.shake_cycles < 0:
            raise ParameterError(f'protocol shake_cycles must be an integer >= 0, got '
                                 f'{self.shake_cycles!r}')
        for name in ('timestep', 'control_period', 'slip_distance', 'slip_angle',
                     'push_distance', 'push_angle', 'approach_speed', 'lift_time'):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f'protocol {name} must be > 0, got {getattr(self, name)!r}')
        if not 1.0e-5 <= self.timestep <= 0.005:
            raise ParameterError(f'protocol timestep must be in [1e-5, 0.005] s, got '
                                 f'{self.timestep!r}')
        if self.control_period < self.timestep:
            raise ParameterError('protocol control_period must be at least the timestep')
        if self.shake_cycles and self.shake_frequency <= 0.0:
            raise ParameterError('protocol shake_frequency must be > 0 Hz when shaking')
        if self.pre_grasp_opening not in ('clearance', 'max'):
            raise ParameterError(f"protocol pre_grasp_opening must be 'clearance' or 'max', got "
                                 f'{self.pre_grasp_opening!r}')
        if self.pad_model not in PAD_MODELS:
            raise ParameterError(f'protocol pad_model must be one of {PAD_MODELS}, got '
                                 f'{self.pad_model!r}')
        grid = self.pad_grid
        if (not isinstance(grid, (tuple, list)) or len(grid) != 2
                or not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 50
                           for n in grid)):
            raise ParameterError(f'protocol pad_grid must be two integers in [1, 50] (points '
                                 f'across and along the pad), got {grid!r}')
        if grid[0] * grid[1] > MAX_PAD_GRID_POINTS:
            raise ParameterError(f'protocol pad_grid {tuple(grid)} has {grid[0] * grid[1]} '
                                 f'points per pad, more than {MAX_PAD_GRID_POINTS} (the '
                                 f"contact solver's memory grows with their square); use a "
                                 f'coarser grid such as (15, 23)')
        gravity_vector(self.gravity)

    @property
    def steps_per_control(self):
        """Return the MuJoCo steps per control period."""
        return max(1, int(round(self.control_period / self.timestep)))


def gravity_vector(gravity):
    """
    Return the unit gravity direction of a name or a vector.

    Parameters
    ----------
    gravity : str or (3,) float64
        A key of ``GRAVITY_DIRECTIONS`` or a non-zero vector (normalised).

    """
    if isinstance(gravity, str):
        if gravity not in GRAVITY_DIRECTIONS:
            raise ParameterError(f'gravity must be one of {sorted(GRAVITY_DIRECTIONS)} or a '
                                 f'3-vector, got {gravity!r}')
        return np.array(GRAVITY_DIRECTIONS[gravity])
    vector = np.asarray(gravity, dtype=np.float64)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)) or np.linalg.norm(vector) < 1e-9:
        raise ParameterError(f'gravity must be a finite non-zero 3-vector or a name, got '
                             f'{gravity!r}')
    return vector / np.linalg.norm(vector)


def _minimum_jerk(tau):
    tau = min(1.0, max(0.0, tau))
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


class _Trial:
    """State of one running trial (see ``run_trial``)."""

    def __init__(self, sim, protocol):
        self.sim = sim
        self.protocol = protocol
        self.mujoco = sim.mujoco
        self.model = sim.model
        self.data = sim.data
        self.hand_target = np.zeros(6)
        self.finger_speed = 0.0
        self.pad_touched = [False, False]
        self.reference = None
        self.snapshot = None

    def step(self, duration, target=None):
        """Advance ``duration`` s; ``target(t)`` gives the 6 hand targets; yield after each."""
        protocol = self.protocol
        period = protocol.steps_per_control * protocol.timestep
        count = max(1, int(round(duration / period)))
        for index in range(count):
            if target is not None:
                self.hand_target = target((index + 1) * period)
            self.data.ctrl[self.sim.hand_actuators] = self.hand_target
            self.data.ctrl[self.sim.finger_actuators] = self.finger_speed
            self.mujoco.mj_step(self.model, self.data, nstep=protocol.steps_per_control)
            yield index

    def pad_contacts(self):
        """Return (pad -y touches object, pad +y touches object, any penetration depth)."""
        data = self.data
        touching = [False, False]
        count = data.ncon
        if count:
            pairs = data.contact.geom[:count]
            dist = data.contact.dist[:count]
            on_object = np.isin(pairs, self.sim.object_geoms).any(axis=1)
            gripper = self.sim.gripper
            for side, geoms in enumerate(self.sim.pad_geoms):
                touching[side] = bool(np.any(on_object & np.isin(pairs, geoms).any(axis=1)
                                             & (dist < 0.0)))
                if touching[side]:
                    continue
                # The finger box's inner face over the pad's length (see model.py).
                box = on_object & (pairs == self.sim.finger_geoms[side]).any(axis=1) & (
                    dist < 0.0)
                if not np.any(box):
                    continue
                body = self.sim.finger_bodies[side]
                local = ((data.contact.pos[:count][box] - data.xpos[body])
                         @ data.xmat[body].reshape(3, 3))
                touching[side] = bool(np.any(
                    (np.abs(local[:, 0]) <= 0.5 * gripper.finger_width + FACE_TOLERANCE)
                    & (np.abs(local[:, 2]) <= 0.5 * gripper.pad_length + FACE_TOLERANCE)
                    & (np.abs(local[:, 1]) <= gripper.indentation_depth + FACE_TOLERANCE)))
        return touching

    def gripper_penetration(self):
        """Return the deepest penetration between gripper and object geoms, metres (>= 0)."""
        data = self.data
        count = data.ncon
        if not count:
            return 0.0
        pairs = data.contact.geom[:count]
        on_object = np.isin(pairs, self.sim.object_geoms).any(axis=1)
        on_gripper = np.isin(pairs, self.sim.gripper_geoms).any(axis=1)
        mask = on_object & on_gripper
        if not np.any(mask):
            return 0.0
        return float(max(0.0, -np.min(data.contact.dist[:count][mask])))

    def object_pose(self):
        """Return the object's (position (3,), rotation (3, 3)) in the world."""
        body = self.sim.object_body
        return self.data.xpos[body].copy(), self.data.xmat[body].reshape(3, 3).copy()

    def hand_pose(self):
        """Return the hand's (position (3,), rotation (3, 3)) in the world."""
        body = self.sim.hand_body
        return self.data.xpos[body].copy(), self.data.xmat[body].reshape(3, 3).copy()

    def relative(self):
        """Return the object pose in the hand frame (position, rotation)."""
        hand_p, hand_r = self.hand_pose()
        obj_p, obj_r = self.object_pose()
        return hand_r.T @ (obj_p - hand_p), hand_r.T @ obj_r

    def mark_reference(self):
        """Remember the object's pose in the hand (end of closing)."""
        position, rotation = self.relative()
        # Object-frame coordinates of the material point at the hand origin.
        self.reference = (rotation, rotation.T @ (-position))

    def slip(self):
        """Return (slip distance m, slip angle rad) since ``mark_reference``."""
        position, rotation = self.relative()
        reference_rotation, point = self.reference
        moved = position + rotation @ point
        return float(np.linalg.norm(moved)), rotation_angle(rotation @ reference_rotation.T)

    def com_motion(self, start_com):
        """Return (centre-of-mass displacement m, rotation rad) since the start."""
        body = self.sim.object_body
        com = self.data.xipos[body]
        _, rotation = self.object_pose()
        return float(np.linalg.norm(com - start_com)), rotation_angle(rotation)


def run_trial(sim, position, rotation, opening_width, grip_force, protocol,
              keep_snapshot=False):
    """
    Run one trial of the protocol on a prepared model.

    Parameters
    ----------
    sim : SimModel
        The compiled model, contact parameters already set (``SimModel.set_contact``).
    position : (3,) float64, metres
        Grasp position (gripper frame origin) in the mesh frame, noise included.
    rotation : (3, 3) float64
        Grasp orientation: columns gripper x, y, z in the mesh frame.
    opening_width : float, metres
        Distance between the pad faces at first touch.
    grip_force : float, newtons
        Force of each finger.
    protocol : Protocol
        Trial parameters.
    keep_snapshot : bool
        Keep ``qpos`` at the end of the hold in the result (for pictures).

    Returns
    -------
    TrialResult
        Without the noise fields (the caller fills them).

    """
    started = time.perf_counter()
    gripper = sim.gripper
    nan = float('nan')

    def finish(reason, phase, slip=(nan, nan), trial=None):
        snapshot = None
        if trial is not None and keep_snapshot:
            snapshot = trial.snapshot if trial.snapshot is not None else trial.data.qpos.copy()
        sim_time = float(sim.data.time) if trial is not None else 0.0
        return results.TrialResult(
            success=reason == results.REASON_SUCCESS, reason=reason, slip_distance=slip[0],
            slip_angle=slip[1], sim_time=sim_time, wall_time=time.perf_counter() - started,
            phase=phase, snapshot=snapshot)

    pre_opening = opening_width + 2.0 * protocol.clearance
    if protocol.pre_grasp_opening == 'max':
        pre_opening = gripper.max_opening
    if opening_width > gripper.max_opening or pre_opening > gripper.max_opening + 1e-12:
        return finish(results.REASON_OVER_STROKE, 'check')
    mujoco = sim.mujoco
    model, data = sim.model, sim.data
    standoff = gripper.finger_depth if protocol.standoff is None else protocol.standoff
    down = gravity_vector(protocol.gravity)
    model.opt.gravity[:] = 0.0
    model.body_pos[sim.carriage_body] = position
    model.body_quat[sim.carriage_body] = (1.0, 0.0, 0.0, 0.0)
    model.body_quat[sim.hand_body] = quaternion_wxyz(rotation)
    mujoco.mj_resetData(model, data)
    approach = np.asarray(rotation)[:, 2]
    start = np.zeros(6)
    start[:3] = -standoff * approach
    data.qpos[sim.hand_qpos] = start
    finger_start = 0.5 * (gripper.max_opening - pre_opening)
    data.qpos[sim.finger_qpos] = finger_start
    mujoco.mj_forward(model, data)
    trial = _Trial(sim, protocol)
    trial.hand_target = start.copy()
    if trial.gripper_penetration() > 1e-5:
        return finish(results.REASON_COLLISION_AT_START, 'check', trial=trial)
    start_com = data.xipos[sim.object_body].copy()

    def pushed():
        distance, angle = trial.com_motion(start_com)
        return distance > protocol.push_distance or angle > protocol.push_angle

    # 2. Approach.
    approach_time = max(standoff / protocol.approach_speed, protocol.control_period)

    def approach_target(t):
        target = start.copy()
        target[:3] = start[:3] * (1.0 - _minimum_jerk(t / approach_time))
        return target

    for _ in trial.step(approach_time, approach_target):
        if pushed():
            return finish(results.REASON_PUSHED_AWAY, 'approach', trial=trial)
    trial.hand_target = np.zeros(6)
    # 3. Close until both fingers are still.
    trial.finger_speed = sim.dynamics.closing_speed
    still = 0.0
    period = protocol.steps_per_control * protocol.timestep
    for _ in trial.step(protocol.close_timeout):
        touching = trial.pad_contacts()
        trial.pad_touched = [a or b for a, b in zip(trial.pad_touched, touching)]
        speed = np.abs(data.qvel[sim.finger_dof]).max()
        moved = data.qpos[sim.finger_qpos] - finger_start
        still = still + period if (speed < 1e-3 and moved.min() > 1e-4) else 0.0
        if still >= protocol.settle_time:
            break
    touching = trial.pad_contacts()
    if not all(trial.pad_touched):
        return finish(results.REASON_NO_CONTACT, 'close', trial=trial)
    if pushed() or not all(touching):
        return finish(results.REASON_PUSHED_AWAY, 'close', trial=trial)
    if np.any(data.qpos[sim.finger_qpos] > sim.stroke - 1e-4):
        return finish(results.REASON_OVER_STROKE, 'close', trial=trial)
    trial.mark_reference()

    def watch():
        slip = trial.slip()
        return slip if slip[0] > protocol.slip_distance else None

    # 4. Gravity on, settle, lift.
    model.opt.gravity[:] = protocol.gravity_magnitude * down
    lifted = np.zeros(6)
    lifted[:3] = -protocol.lift_height * down
    phases = [('lift', results.REASON_DROPPED_LIFTING, protocol.settle_time, None),
              ('lift', results.REASON_DROPPED_LIFTING, protocol.lift_time,
               lambda t: lifted * _minimum_jerk(t / protocol.lift_time)),
              ('hold', results.REASON_DROPPED_HOLDING, protocol.hold_time, lambda t: lifted)]
    if protocol.shake_cycles:
        axis = _shake_axis(np.asarray(rotation)[:, 1], np.asarray(rotation)[:, 0], down)
        omega = 2.0 * math.pi * protocol.shake_frequency

        def shake_target(t):
            target = lifted.copy()
            wave = math.sin(omega * t)
            target[:3] += protocol.shake_amplitude * wave * (-down)
            target[3:] = euler_xyz(rotation_matrix(axis * protocol.shake_angle * wave))
            return target

        phases.append(('shake', results.REASON_DROPPED_SHAKING,
                       protocol.shake_cycles / protocol.shake_frequency, shake_target))
        phases.append(('shake', results.REASON_DROPPED_SHAKING, protocol.settle_time,
                       lambda t: lifted))
    for phase, reason, duration, target in phases:
        if phase == 'shake' and trial.snapshot is None:
            trial.snapshot = data.qpos.copy()
        for _ in trial.step(duration, target):
            slip = watch()
            if slip is not None:
                return finish(reason, phase, slip, trial)
    slip = trial.slip()
    if slip[1] > protocol.slip_angle:
        return finish(results.REASON_ROTATED, 'done', slip, trial)
    return finish(results.REASON_SUCCESS, 'done', slip, trial)


def _shake_axis(closing, lateral, down):
    """Return the unit horizontal axis (perpendicular to gravity) closest to ``closing``."""
    for candidate in (closing, lateral, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        horizontal = candidate - float(candidate @ down) * down
        norm = float(np.linalg.norm(horizontal))
        if norm > 1e-6:
            return horizontal / norm
    return np.array([1.0, 0.0, 0.0])
