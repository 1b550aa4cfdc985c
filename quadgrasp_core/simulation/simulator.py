"""
Public entry points of the physics check: ``GraspSimulator``, ``simulate_grasp(s)``.

``GraspSimulator`` builds the object model once (mass properties, convex pieces, compiled
MuJoCo model) and runs any number of grasps on it; ``simulate_grasp`` and ``simulate_grasps``
are one-call wrappers. Inputs are plain arrays in the mesh frame (metres, kg, N).
"""

import dataclasses
import math
import numbers

import numpy as np
from quadgrasp_core import mass as mass_module
from quadgrasp_core.errors import MeshError, ParameterError, SimulationError
from quadgrasp_core.simulation import convex
from quadgrasp_core.simulation import model as model_module
from quadgrasp_core.simulation import protocol as protocol_module
from quadgrasp_core.simulation import results
from quadgrasp_core.simulation import rotations

#: Default torsional length scale e_n of the pads, metres (see docs/simulation.md).
DEFAULT_TORSIONAL_LENGTH = 0.005
#: Default grip force per finger, newtons.
DEFAULT_GRIP_FORCE = 10.0
# Largest number of trials per grasp (a unit mistake beyond).
_MAX_TRIALS = 100000
#: Most contacts a grid point is given arena for when MuJoCo drops some (``_trial``).
MAX_CONTACTS_PER_POINT = 4
# Lightest and heaviest object the simulation accepts (kg); outside is a unit mistake.
_MASS_RANGE = (1.0e-5, 1.0e3)


def _positive(name, value, unit, upper=None):
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not math.isfinite(value) or value <= 0.0):
        raise ParameterError(f'{name} must be a finite number > 0 {unit}, got {value!r}')
    if upper is not None and value > upper:
        raise ParameterError(f'{name} must be at most {upper:g} {unit}, got {value!r}')
    return float(value)


def check_mesh(vertices, faces):
    """
    Return the mesh arrays as float64 / int64 after checking them.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Vertex positions in the mesh (object) frame.
    faces : (m, 3) int64
        Vertex indices of the triangles.

    Raises ``MeshError`` for a wrong shape, non-finite coordinates, indices out of range or an
    empty mesh.

    """
    try:
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces)
    except (TypeError, ValueError) as error:
        raise MeshError(f'vertices and faces must be numeric arrays: {error}') from None
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise MeshError(f'vertices must have shape (n, 3) with n >= 4 (metres), got '
                        f'{vertices.shape}')
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 4:
        raise MeshError(f'faces must have shape (m, 3) with m >= 4 (vertex indices), got '
                        f'{faces.shape}')
    if not np.issubdtype(faces.dtype, np.integer):
        raise MeshError(f'faces must hold integer vertex indices, got dtype {faces.dtype}')
    if not np.all(np.isfinite(vertices)):
        raise MeshError('vertices contain NaN or infinite coordinates; send finite metres')
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f'faces index vertices out of range [0, {len(vertices) - 1}]: '
                        f'min {faces.min()}, max {faces.max()}')
    return vertices, faces.astype(np.int64)


def check_pose(position, rotation, opening_width):
    """
    Return a grasp pose as float64 arrays after checking it.

    Parameters
    ----------
    position : (3,) float64, metres
        Gripper frame origin in the mesh frame.
    rotation : (3, 3) float64
        Columns gripper x, y, z in the mesh frame (a proper rotation within 1e-6).
    opening_width : float, metres
        Distance between the pad faces at first touch, > 0.

    Raises ``ParameterError`` naming the bad value.

    """
    p = np.asarray(position, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ParameterError(f'position must be 3 finite numbers (metres, mesh frame), got '
                             f'{position!r}')
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ParameterError(f'rotation must be a finite (3, 3) matrix (columns gripper x, y, '
                             f'z), got shape {r.shape}')
    if (np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(r) - 1.0) > 1e-6):
        raise ParameterError('rotation must be a proper rotation matrix (orthonormal columns '
                             'gripper x, y, z with x = y cross z, det +1)')
    width = _positive('opening_width', opening_width, 'm', upper=2.0)
    return p, r, width


class GraspSimulator:
    """
    The physics check of one object with one gripper (the object model is built once).

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Object mesh vertices in the mesh frame.
    faces : (m, 3) int64
        Object mesh triangles.
    gripper : Gripper
        The gripper (``quadgrasp_core.gripper``).
    mass : float or None, kg
        Object mass; None: ``density`` times the mesh volume.
    density : float, kg/m^3
        Density for what is not given.
    center_of_mass : (3,) float64 or None, metres
        Centre of mass in the mesh frame; None: from the mesh.
    inertia : (3, 3) float64 or None, kg m^2
        Inertia about the centre of mass (mesh axes); None: from the mesh.
    protocol : Protocol or None
        Trial parameters (its timestep is compiled into the model).
    coacd_params : CoacdParams or None
        Convex decomposition settings.
    cache_dir : path-like, False or None
        Decomposition cache directory (None: the default, False: none).
    visual : bool
        Keep the full mesh as a visual geom (for pictures).
    pieces : sequence of (k_i, 3) float64 arrays, metres, or None
        Convex collision pieces (mesh frame) to use instead of decomposing the mesh
        (``convex.given_pieces``); None: ``convex.convex_pieces``.

    """

    def __init__(self, vertices, faces, gripper, mass=None, density=mass_module.DEFAULT_DENSITY,
                 center_of_mass=None, inertia=None, protocol=None, coacd_params=None,
                 cache_dir=None, visual=True, pieces=None):
        """Build the object model (see the class docstring)."""
        if not hasattr(gripper, 'pad_stiffness') or not hasattr(gripper, 'max_opening'):
            raise ParameterError(f'gripper must be a quadgrasp_core.gripper.Gripper (e.g. '
                                 f'load_gripper("robotiq_2f85")), got {type(gripper).__name__}')
        self.protocol = protocol_module.Protocol() if protocol is None else protocol
        if not isinstance(self.protocol, protocol_module.Protocol):
            raise ParameterError(f'protocol must be a Protocol, got '
                                 f'{type(self.protocol).__name__}')
        vertices, faces = check_mesh(vertices, faces)
        _positive('density', density, 'kg/m^3', upper=1.0e5)
        self.gripper = gripper
        self.mass_properties = resolve_mass(vertices, faces, mass, density, center_of_mass,
                                            inertia)
        self.pieces = (convex.convex_pieces(vertices, faces, coacd_params, cache_dir)
                       if pieces is None else convex.given_pieces(pieces))
        self.vertices, self.faces = vertices, faces
        self.visual = visual
        self.sim = self._model(self.protocol)

    def _model(self, protocol, contacts_per_point=1):
        return model_module.SimModel(
            self.pieces.vertices, self.gripper, self.mass_properties,
            visual=(self.vertices, self.faces) if self.visual else None,
            timestep=protocol.timestep, pad_model=protocol.pad_model,
            pad_grid=protocol.pad_grid, contacts_per_point=contacts_per_point)

    def _trial(self, contact, protocol, *pose, keep_snapshot=False):
        """
        Run one trial (``protocol.run_trial``) on this simulator's model and return it.

        ``contact``: the ``SimModel.set_contact`` arguments. When MuJoCo dropped contacts for
        want of arena, or ran out of it (``mujoco.FatalError``: out of memory), as grid points
        pressing on two convex pieces at a seam make it, the model is compiled again with
        arena for twice as many contacts a point and the trial run again, up to
        ``MAX_CONTACTS_PER_POINT``; past that, ``SimulationError``.
        """
        while True:
            try:
                outcome = protocol_module.run_trial(self.sim, *pose, protocol,
                                                    keep_snapshot=keep_snapshot)
                if not self.sim.constraints_dropped():
                    return outcome
            except self.sim.mujoco.FatalError as error:
                # The noslip solver's dense matrices did not fit (the constraints did).
                if 'out of memory' not in str(error):
                    raise
            if (self.sim.pad_model != 'grid'
                    or self.sim.contacts_per_point >= MAX_CONTACTS_PER_POINT):
                remedy = ('fewer pad grid points (Protocol.pad_grid)'
                          if self.sim.pad_model == 'grid'
                          else 'fewer convex pieces (CoacdParams.max_convex_hull)')
                raise SimulationError(
                    f'MuJoCo dropped contacts in a trial ({self.sim.pad_model} pads, '
                    f'{len(self.pieces.vertices)} convex pieces, arena for '
                    f'{self.sim.contacts_per_point} contacts a pad point): simulate with '
                    f'{remedy}')
            self.sim = self._model(protocol, 2 * self.sim.contacts_per_point)
            self.sim.set_contact(*contact)

    def simulate(self, position, rotation, opening_width, trials=1, seed=0, friction=None,
                 grip_force=DEFAULT_GRIP_FORCE, torsional_length=None, protocol=None,
                 keep_snapshots=False):
        """
        Run the trials of one grasp and return their ``SimulationResult``.

        Parameters
        ----------
        position : (3,) float64, metres
            Grasp position in the mesh frame.
        rotation : (3, 3) float64
            Columns gripper x, y, z in the mesh frame.
        opening_width : float, metres
            Pad distance at first touch.
        trials : int
            Number of trials, >= 1 (trial 0 without noise).
        seed : int
            Seed of the pose noise.
        friction : float or None
            Pad friction coefficient; None: the gripper's ``friction_coefficient``.
        grip_force : float, newtons
            Force per finger, clipped to the gripper's ``max_grip_force``.
        torsional_length : float or None, metres
            Torsional length e_n; None: ``DEFAULT_TORSIONAL_LENGTH``. Not used by the grid
            pad (``Protocol.pad_model='grid'``), whose torsion comes from its points.
        protocol : Protocol or None
            Trial parameters; None: the simulator's (the timestep must match it).
        keep_snapshots : bool
            Keep the state at the end of the hold in each trial (drawn by ``render.render_state``).

        """
        position, rotation, opening_width = check_pose(position, rotation, opening_width)
        if isinstance(trials, bool) or not isinstance(trials, numbers.Integral) \
                or not 1 <= trials <= _MAX_TRIALS:
            raise ParameterError(f'trials must be an integer in [1, {_MAX_TRIALS}], got '
                                 f'{trials!r}')
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ParameterError(f'seed must be an integer >= 0, got {seed!r}')
        protocol = self.protocol if protocol is None else protocol
        if not isinstance(protocol, protocol_module.Protocol):
            raise ParameterError(f'protocol must be a Protocol, got {type(protocol).__name__}')
        pads = (protocol.pad_model, tuple(protocol.pad_grid))
        if pads != (self.sim.pad_model, self.sim.pad_grid):
            self.sim = self._model(protocol)  # another pad geometry: compile it
        if protocol.timestep != self.sim.model.opt.timestep:
            self.sim.model.opt.timestep = protocol.timestep
        friction = (self.gripper.friction_coefficient if friction is None
                    else _positive('friction', friction, '(dimensionless)', upper=5.0))
        torsional_length = (DEFAULT_TORSIONAL_LENGTH if torsional_length is None
                            else _positive('torsional_length', torsional_length, 'm', 0.5))
        grip_force = _positive('grip_force', grip_force, 'N')
        warnings = []
        if self.mass_properties.warning:
            warnings.append(self.mass_properties.warning)
        if grip_force > self.gripper.max_grip_force:
            warnings.append(f'grip force {grip_force:g} N clipped to the gripper '
                            f'max_grip_force {self.gripper.max_grip_force:g} N')
            grip_force = self.gripper.max_grip_force
        stiffness, capped = self.sim.set_contact(friction, torsional_length, grip_force)
        if capped:
            nominal = (self.gripper.pad_stiffness * self.gripper.pad_width
                       * self.gripper.pad_length)
            warnings.append(f'pad contact stiffness capped at {stiffness:.3g} N/m (Winkler '
                            f'value {nominal:.3g} N/m) for stability at timestep '
                            f'{protocol.timestep:g} s')
        rng = np.random.default_rng(int(seed))
        outcomes = []
        for index in range(int(trials)):
            offset = np.zeros(3)
            turn = np.zeros(3)
            if index > 0:
                offset = rng.normal(0.0, protocol.position_noise, 3)
                turn = rng.normal(0.0, protocol.angle_noise, 3)
            noisy_rotation = rotations.rotation_matrix(turn) @ rotation
            outcome = self._trial((friction, torsional_length, grip_force), protocol,
                                  position + offset, noisy_rotation, opening_width, grip_force,
                                  keep_snapshot=keep_snapshots)
            outcomes.append(_with_noise(outcome, offset, turn))
        return results.SimulationResult(
            trials=tuple(outcomes), grip_force=grip_force, friction=friction,
            torsional_length=(torsional_length if self.sim.pad_model == 'ellipsoid'
                              else float('nan')),
            pad_stiffness=stiffness, mass=self.mass_properties.mass, warnings=tuple(warnings),
            pad_model=self.sim.pad_model)


def _with_noise(outcome, offset, turn):
    return dataclasses.replace(outcome, position_noise=offset, angle_noise=turn)


def simulate_grasp(vertices, faces, gripper, position, rotation, opening_width, mass=None,
                   density=mass_module.DEFAULT_DENSITY, center_of_mass=None, inertia=None,
                   trials=1, seed=0, friction=None, grip_force=DEFAULT_GRIP_FORCE,
                   torsional_length=None, protocol=None, cache_dir=None):
    """
    Check one grasp in MuJoCo and return its ``SimulationResult``.

    Parameters
    ----------
    vertices, faces, gripper, mass, density, center_of_mass, inertia, protocol, cache_dir :
        As for ``GraspSimulator`` (built without the visual mesh).
    position, rotation, opening_width, trials, seed, friction, grip_force, torsional_length :
        As for ``GraspSimulator.simulate``: the grasp in the mesh frame and its trials.

    """
    simulator = GraspSimulator(vertices, faces, gripper, mass, density, center_of_mass,
                               inertia, protocol, cache_dir=cache_dir, visual=False)
    return simulator.simulate(position, rotation, opening_width, trials, seed, friction,
                              grip_force, torsional_length)


def simulate_grasps(vertices, faces, gripper, grasps, mass=None,
                    density=mass_module.DEFAULT_DENSITY, center_of_mass=None, inertia=None,
                    trials=1, seed=0, friction=None, grip_force=DEFAULT_GRIP_FORCE,
                    torsional_length=None, protocol=None, cache_dir=None):
    """
    Check several grasps of one object (one model) and return a list of results.

    Parameters
    ----------
    vertices, faces, gripper :
        As in ``simulate_grasp``.
    grasps : sequence
        Each ``(position (3,) m, rotation (3, 3), opening_width m)``, or an object with those
        attributes (e.g. the planner's grasps); a fourth tuple item or an attribute
        ``torsional_length`` (metres) overrides ``torsional_length`` for that grasp.
    mass, density, center_of_mass, inertia :
        As in ``simulate_grasp``.
    trials : int
        Trials per grasp.
    seed : int
        Grasp i uses the seed sequence ``[seed, i]``.
    friction, grip_force, torsional_length, protocol, cache_dir :
        As in ``simulate_grasp``.

    """
    simulator = GraspSimulator(vertices, faces, gripper, mass, density, center_of_mass,
                               inertia, protocol, cache_dir=cache_dir, visual=False)
    out = []
    for index, grasp in enumerate(grasps):
        position, rotation, width, length = unpack_grasp(grasp)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ParameterError(f'seed must be an integer >= 0, got {seed!r}')
        grasp_seed = int(np.random.SeedSequence([int(seed), index]).generate_state(1)[0])
        out.append(simulator.simulate(position, rotation, width, trials, grasp_seed, friction,
                                      grip_force, length if length is not None
                                      else torsional_length))
    return out


def unpack_grasp(grasp):
    """
    Return ``(position, rotation, opening_width, torsional_length or None)`` of a grasp.

    Parameters
    ----------
    grasp : tuple or object
        ``(position, rotation, opening_width[, torsional_length])`` or an object with
        attributes ``position``, ``rotation``, ``opening_width``.

    """
    if all(hasattr(grasp, name) for name in ('position', 'rotation', 'opening_width')):
        return (grasp.position, grasp.rotation, grasp.opening_width,
                getattr(grasp, 'torsional_length', None))
    try:
        items = tuple(grasp)
    except TypeError:
        raise ParameterError(f'a grasp must be (position, rotation, opening_width) or have '
                             f'those attributes, got {type(grasp).__name__}') from None
    if len(items) not in (3, 4):
        raise ParameterError(f'a grasp tuple must have 3 or 4 items (position, rotation, '
                             f'opening_width[, torsional_length]), got {len(items)}')
    return items[0], items[1], items[2], items[3] if len(items) == 4 else None


def resolve_mass(vertices, faces, mass=None, density=mass_module.DEFAULT_DENSITY,
                 center_of_mass=None, inertia=None):
    """
    Return the object's mass properties from what the caller gave.

    Parameters
    ----------
    vertices, faces
        The object mesh, as for ``convex.convex_pieces``.
    mass : float or None, kg
        Total mass; None computes it from ``density`` and the mesh volume.
    density : float, kg/m^3
        Used for what is not given (the mass, or the shape of the inertia).
    center_of_mass : (3,) float64 or None, metres
        Centre of mass in the mesh frame; None computes it from the mesh.
    inertia : (3, 3) float64 or None, kg m^2
        Inertia about the centre of mass in mesh axes; None: the mesh's, scaled to ``mass``.

    Raises ``ParameterError`` for a mass outside (1e-5, 1e3] kg, a non-finite centre of mass
    or an inertia that is not symmetric positive definite.

    """
    if mass is not None:
        if (isinstance(mass, bool) or not isinstance(mass, (int, float, np.floating))
                or not np.isfinite(mass) or not _MASS_RANGE[0] <= mass <= _MASS_RANGE[1]):
            raise ParameterError(f'mass must be a number in [{_MASS_RANGE[0]:g}, '
                                 f'{_MASS_RANGE[1]:g}] kg, got {mass!r}')
    computed = None
    if mass is None or center_of_mass is None or inertia is None:
        computed = mass_module.mass_properties(vertices, faces, density=density)
    total = float(mass) if mass is not None else computed.mass
    if not _MASS_RANGE[0] <= total <= _MASS_RANGE[1]:
        raise ParameterError(f'the object mass {total:.4g} kg (from density {density!r} kg/m^3) '
                             f'is outside [{_MASS_RANGE[0]:g}, {_MASS_RANGE[1]:g}] kg: check '
                             'the mesh units (metres) or pass mass')
    if center_of_mass is None:
        center = computed.center_of_mass
    else:
        center = np.asarray(center_of_mass, dtype=np.float64)
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise ParameterError(f'center_of_mass must be 3 finite numbers (metres, mesh '
                                 f'frame), got {center_of_mass!r}')
    if inertia is None:
        tensor = computed.inertia * (total / computed.mass)
    else:
        tensor = np.asarray(inertia, dtype=np.float64)
        if tensor.shape != (3, 3) or not np.all(np.isfinite(tensor)):
            raise ParameterError(f'inertia must be a finite (3, 3) array (kg m^2), got shape '
                                 f'{tensor.shape}')
        if not np.allclose(tensor, tensor.T, rtol=1e-6, atol=1e-12):
            raise ParameterError('inertia must be symmetric (kg m^2 about the centre of mass)')
        if np.linalg.eigvalsh(tensor).min() <= 0.0:
            raise ParameterError('inertia must be positive definite (kg m^2 about the centre '
                                 'of mass)')
    # Nothing was computed when the caller gave everything: volume and closedness unknown.
    return mass_module.MassProperties(
        volume=computed.volume if computed is not None else float('nan'), mass=total,
        center_of_mass=center, inertia=tensor,
        closed=computed.closed if computed is not None else False,
        warning=computed.warning if computed is not None else '')
