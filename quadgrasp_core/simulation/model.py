"""
The MuJoCo model of the physics check: a free object and a driven parallel gripper.

World frame = the mesh frame of the object. The object is a free body (the caller's mass
properties, collision geoms = the convex pieces of ``convex.py``); the hand rides a carriage
of six position-driven joints, so it follows a prescribed trajectory while contact forces act
on it; the two fingers slide along the gripper's y, coupled by an equality constraint, each
closed by a velocity actuator whose force is clamped to the grip force. A pad is either a flat
ellipsoid (``pad_model='ellipsoid'``: one soft-finger contact, condim 6, torsion mu e_n given)
or a grid of small spheres over its footprint (``'grid'``: sliding friction only, condim 3;
torsion and tilting come from the distribution of the point forces); its MuJoCo stiffness is
set from the Winkler pad stiffness (``pad_contact_parameters``). Bodies, geometry, soft-pad
mapping and its limits: ``docs/simulation.md``, "The model".
"""

import ctypes.util
import dataclasses
import math
import os
import sys

import numpy as np

#: Constant impedance of the pad contacts (solimp dmin = dmax).
PAD_IMPEDANCE = 0.95
#: Damping ratio of the pad contacts.
PAD_DAMPING_RATIO = 1.0
#: Rolling friction length scale of the pads, metres (small: a pad hardly resists rolling).
ROLLING_LENGTH = 1.0e-4
#: Iterations of MuJoCo's no-slip solver (removes the creep of soft friction).
NOSLIP = 5
#: MuJoCo's ratio of frictional to normal impedance (elliptic cones) of the ellipsoid pad.
IMPRATIO = 10.0
#: The same for the grid pad: at 10 its points' soft friction let a small curved patch turn
#: from 0.4 of its Coulomb torsion on (docs/simulation.md, "Hard friction of the grid pad").
GRID_IMPRATIO = 1000.0

#: The pad models of ``build_mjcf``.
PAD_MODELS = ('ellipsoid', 'grid')
#: Default points of a grid pad across (gripper x) and along (gripper z) the pad.
DEFAULT_PAD_GRID = (5, 7)
#: Most points of one grid pad (``Protocol.pad_grid``): the noslip solver builds dense
#: matrices of the square of the constraint rows, 3 per pressed point (``arena_bytes``).
MAX_PAD_GRID_POINTS = 400
# Bytes of MuJoCo's arena per squared constraint row (the noslip solver's dense AR matrix and
# its workspace, 8-byte floats, twice), the rows besides the pads' points (finger boxes, palm,
# table), and the least arena of a grid model (MuJoCo's own guess for these models is 14 MiB).
_ARENA_BYTES_PER_ROW2 = 16
_OTHER_ROWS = 64
_MIN_ARENA = 16 * 2 ** 20

GRIPPER_JOINTS = ('slide_x', 'slide_y', 'slide_z', 'hinge_x', 'hinge_y', 'hinge_z')


@dataclasses.dataclass(frozen=True)
class HandDynamics:
    """
    Masses and servo gains of the simulated hand (not in the gripper preset).

    Attributes
    ----------
    hand_mass : float, kg
        Mass of the palm body.
    finger_mass : float, kg
        Mass of each finger body (pad included).
    finger_armature : float, kg
        Reflected inertia of each finger drive, added to the finger's mass along its joint.
    closing_speed : float, m/s
        Speed a free finger closes at (the Robotiq 2F-85 closes at 20-150 mm/s).
    slide_kp, slide_kv : float, N/m and N s/m
        Position servo of the hand translations.
    hinge_kp, hinge_kv : float, N m/rad and N m s/rad
        Position servo of the hand rotations.
    slide_armature : float, kg
        Armature of the hand slide joints.
    hinge_armature : float, kg m^2
        Armature of the hand hinge joints.

    """

    hand_mass: float = 1.0
    finger_mass: float = 0.1
    finger_armature: float = 0.1
    closing_speed: float = 0.1
    slide_kp: float = 2.0e4
    slide_kv: float = 600.0
    hinge_kp: float = 200.0
    hinge_kv: float = 6.0
    slide_armature: float = 1.0
    hinge_armature: float = 0.02


def pad_grid_points(gripper, grid=DEFAULT_PAD_GRID):
    """
    Return the contact points of a grid pad in the pad plane: the centres of equal cells.

    Parameters
    ----------
    gripper : Gripper
        The gripper (pad_width along x, pad_length along z).
    grid : (2,) int
        Points across (x) and along (z) the pad.

    Returns
    -------
    (grid[0] * grid[1], 2) float64, metres
        (x, z) of each point from the pad centre, x varying fastest.

    """
    across, along = (int(n) for n in grid)
    x = gripper.pad_width * ((np.arange(across) + 0.5) / across - 0.5)
    z = gripper.pad_length * ((np.arange(along) + 0.5) / along - 0.5)
    zz, xx = np.meshgrid(z, x, indexing='ij')
    return np.column_stack([xx.ravel(), zz.ravel()])


def pad_contact_parameters(gripper, inverse_mass, timestep, points=1):
    """
    Return the MuJoCo solref, solimp and stiffness of the pad contacts.

    Parameters
    ----------
    gripper : Gripper
        The gripper (pad_stiffness, pad_width, pad_length).
    inverse_mass : float, 1/kg
        MuJoCo's approximation of the contact's inverse effective mass: the sum of the
        translational ``body_invweight0`` of the object and of a finger.
    timestep : float, seconds
        Simulation timestep.
    points : int
        Contacts the pad's stiffness is split between (1: the ellipsoid pad; a grid pad's
        point count: each point gets the stiffness of its share of the area).

    Returns
    -------
    solref : (2,) float64
        (time constant s, damping ratio) of one contact.
    solimp : (5,) float64
        (d, d, width m, midpoint, power).
    stiffness : float, N/m
        The normal stiffness of the whole pad obtained (``points`` times a contact's),
        ``pad_stiffness * pad area`` unless capped.
    capped : bool
        Whether the stability limit (tc >= 2 timesteps) lowered the stiffness.

    """
    stiffness = gripper.pad_stiffness * gripper.pad_width * gripper.pad_length / points
    d = PAD_IMPEDANCE
    zeta = PAD_DAMPING_RATIO
    timeconst = math.sqrt(1.0 / ((1.0 - d) * stiffness * inverse_mass)) / zeta
    capped = False
    if timeconst < 2.0 * timestep:
        timeconst = 2.0 * timestep
        stiffness = 1.0 / ((1.0 - d) * (timeconst * zeta) ** 2 * inverse_mass)
        capped = True
    solref = np.array([timeconst, zeta])
    solimp = np.array([d, d, 0.001, 0.5, 2.0])
    return solref, solimp, float(stiffness * points), capped


def _numbers(values):
    return ' '.join(f'{float(v):.10g}' for v in np.ravel(values))


def _pad_geoms(name, side, gripper, pad_height, pad_model, grid):
    if pad_model == 'ellipsoid':
        return (f'<geom name="{name}_pad" class="pad" type="ellipsoid" '
                f'pos="0 {side * pad_height:.10g} 0" size="{0.5 * gripper.pad_width:.10g} '
                f'{pad_height:.10g} {0.5 * gripper.pad_length:.10g}"/>')
    # Spheres whose apex is the pad face; they fill the soft layer's depth (pad_height).
    radius = 0.5 * pad_height
    return '\n'.join(
        f'<geom name="{name}_pad{index}" class="pad_point" type="sphere" size="{radius:.10g}" '
        f'pos="{x:.10g} {side * radius:.10g} {z:.10g}"/>'
        for index, (x, z) in enumerate(pad_grid_points(gripper, grid)))


def arena_bytes(pad_grid, contacts_per_point=1):
    """
    Return the bytes of MuJoCo's arena a grid-pad model is given (``<size memory>``).

    Every point of both pads may press at once (a flat face), on ``contacts_per_point`` convex
    pieces each (a point over a seam of the object's pieces touches both): 3 constraint rows a
    contact (an elliptic cone of dimension 3), and the noslip solver's dense matrices take
    ``_ARENA_BYTES_PER_ROW2`` bytes per squared row; at least ``_MIN_ARENA``. MuJoCo's own guess
    (14 MiB) overflowed at 15 x 23 points on a can's side (435 contacts).
    """
    rows = 3 * 2 * int(pad_grid[0]) * int(pad_grid[1]) * int(contacts_per_point) + _OTHER_ROWS
    return max(_MIN_ARENA, _ARENA_BYTES_PER_ROW2 * rows * rows)


def build_mjcf(pieces, gripper, mass_properties, visual=None, timestep=0.001,
               dynamics=None, pad_model='ellipsoid', pad_grid=DEFAULT_PAD_GRID,
               contacts_per_point=1):
    """
    Return the MJCF text of the object and the gripper (see the module docstring).

    Parameters
    ----------
    pieces : sequence of (k_i, 3) float64 arrays, metres
        Convex collision pieces of the object in the mesh frame.
    gripper : Gripper
        The gripper preset.
    mass_properties : MassProperties
        Mass kg, centre of mass (3,) m and inertia (3, 3) kg m^2 in the mesh frame.
    visual : tuple of ((n, 3) float64 metres, (m, 3) int64) or None
        Mesh drawn in pictures (not collided); None draws the pieces only.
    timestep : float, seconds
        Simulation timestep.
    dynamics : HandDynamics, optional
        Hand masses and gains.
    pad_model : str
        ``'ellipsoid'`` (one soft-finger contact per pad) or ``'grid'`` (``pad_grid`` spheres).
    pad_grid : (2,) int
        Points of a grid pad across and along it (``pad_grid_points``).
    contacts_per_point : int
        Contacts a grid point is given arena for (``arena_bytes``).

    """
    dynamics = HandDynamics() if dynamics is None else dynamics
    g = gripper
    finger_condim = 6 if pad_model == 'ellipsoid' else 3
    assets = []
    geoms = []
    for index, points in enumerate(pieces):
        assets.append(f'<mesh name="piece{index}" vertex="{_numbers(points)}" '
                      f'inertia="convex"/>')
        geoms.append(f'<geom name="piece{index}" class="object" mesh="piece{index}"/>')
    if visual is not None:
        vertices, faces = visual
        assets.append(f'<mesh name="visual" vertex="{_numbers(vertices)}" '
                      f'face="{" ".join(str(int(i)) for i in np.ravel(faces))}" '
                      f'inertia="shell"/>')
        geoms.append('<geom name="visual" type="mesh" mesh="visual" contype="0" '
                     'conaffinity="0" group="1" mass="0" rgba="0.85 0.75 0.55 1"/>')
    inertia = np.asarray(mass_properties.inertia, dtype=np.float64)
    full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
            inertia[1, 2]]
    palm_z = 0.5 * g.pad_length - g.finger_depth
    finger_z = palm_z + 0.5 * g.finger_depth
    pad_height = min(g.indentation_depth, 0.5 * g.finger_thickness)
    stroke = 0.5 * (g.max_opening - g.min_opening)
    half_open = 0.5 * g.max_opening
    fingers = []
    for name, side in (('finger_minus', -1.0), ('finger_plus', 1.0)):
        # Body frame at the pad face (apex), y pointing from the face into the finger = side.
        box_y = side * 0.5 * (g.finger_thickness + pad_height)
        fingers.append(f"""
        <body name="{name}" pos="0 {side * half_open:.10g} 0" gravcomp="1">
          <joint name="{name}" type="slide" axis="0 {-side:g} 0" range="0 {stroke:.10g}"
                 armature="{dynamics.finger_armature:.10g}" damping="0.5"/>
          <inertial pos="0 {box_y:.10g} {finger_z:.10g}" mass="{dynamics.finger_mass:.10g}"
                    diaginertia="1e-5 1e-5 1e-5"/>
          <geom name="{name}_body" class="finger" type="box"
                pos="0 {box_y:.10g} {finger_z:.10g}"
                size="{0.5 * g.finger_width:.10g} {0.5 * (g.finger_thickness - pad_height):.10g}
                      {0.5 * g.finger_depth:.10g}"/>
          {_pad_geoms(name, side, g, pad_height, pad_model, pad_grid)}
        </body>""")
    joints = []
    for axis_name, axis in zip('xyz', ('1 0 0', '0 1 0', '0 0 1')):
        joints.append(f'<joint name="slide_{axis_name}" type="slide" axis="{axis}" '
                      f'armature="{dynamics.slide_armature:.10g}"/>')
    for axis_name, axis in zip('xyz', ('1 0 0', '0 1 0', '0 0 1')):
        joints.append(f'<joint name="hinge_{axis_name}" type="hinge" axis="{axis}" '
                      f'armature="{dynamics.hinge_armature:.10g}"/>')
    actuators = []
    for joint in GRIPPER_JOINTS:
        kp, kv = ((dynamics.slide_kp, dynamics.slide_kv) if joint.startswith('slide')
                  else (dynamics.hinge_kp, dynamics.hinge_kv))
        actuators.append(f'<position name="{joint}" joint="{joint}" kp="{kp:.10g}" '
                         f'kv="{kv:.10g}"/>')
    finger_kv = 2.0 * g.max_grip_force / dynamics.closing_speed
    for name in ('finger_minus', 'finger_plus'):
        actuators.append(f'<velocity name="{name}" joint="{name}" kv="{finger_kv:.10g}" '
                         f'forcelimited="true" forcerange="{-g.max_grip_force:.10g} '
                         f'{g.max_grip_force:.10g}"/>')
    extent = max(float(np.max(np.ptp(np.concatenate(pieces), axis=0))), g.max_opening)
    mu = g.friction_coefficient
    size = (f'\n  <size memory="{arena_bytes(pad_grid, contacts_per_point):d}"/>'
            if pad_model == 'grid' else '')
    impratio = GRID_IMPRATIO if pad_model == 'grid' else IMPRATIO
    return f"""<mujoco model="quadgrasp_physics_check">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="{timestep:.10g}" gravity="0 0 0" cone="elliptic" impratio="{impratio:.10g}"
          integrator="implicitfast" noslip_iterations="{NOSLIP:d}"/>{size}
  <statistic extent="{2.0 * extent:.10g}" center="0 0 0"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6"/>
  </visual>
  <default>
    <default class="object">
      <geom type="mesh" contype="1" conaffinity="2" condim="6" friction="0 0 0" group="3"
            priority="0" rgba="0.85 0.75 0.55 0.5"/>
    </default>
    <default class="gripper">
      <geom contype="2" conaffinity="1" condim="3" friction="{mu:.10g} 0 0" priority="1"
            rgba="0.35 0.35 0.4 1"/>
    </default>
    <default class="finger">
      <geom contype="2" conaffinity="1" condim="{finger_condim:d}" priority="1"
            friction="{mu:.10g} {mu * 0.005:.10g} {mu * ROLLING_LENGTH:.10g}"
            rgba="0.35 0.35 0.4 1"/>
    </default>
    <default class="pad">
      <geom contype="2" conaffinity="1" condim="6" priority="2"
            friction="{mu:.10g} {mu * 0.005:.10g} {mu * ROLLING_LENGTH:.10g}"
            rgba="0.1 0.45 0.8 1"/>
    </default>
    <default class="pad_point">
      <geom contype="2" conaffinity="1" condim="3" priority="2" friction="{mu:.10g} 0 0"
            rgba="0.1 0.45 0.8 1"/>
    </default>
  </default>
  <asset>
    {"    ".join(line + chr(10) for line in assets)}
  </asset>
  <worldbody>
    <light pos="0 0 {3 * extent:.10g}" dir="0 0 -1" directional="true"/>
    <body name="object">
      <freejoint name="object"/>
      <inertial pos="{_numbers(mass_properties.center_of_mass)}"
                mass="{mass_properties.mass:.10g}" fullinertia="{_numbers(full)}"/>
      {"      ".join(line + chr(10) for line in geoms)}
    </body>
    <body name="carriage" gravcomp="1">
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      {"      ".join(line + chr(10) for line in joints)}
      <body name="hand" gravcomp="1">
        <inertial pos="0 0 {palm_z - 0.5 * g.palm_thickness:.10g}"
                  mass="{dynamics.hand_mass:.10g}" diaginertia="2e-3 2e-3 2e-3"/>
        <geom name="palm" class="gripper" type="box"
              pos="0 0 {palm_z - 0.5 * g.palm_thickness:.10g}"
              size="{0.5 * g.palm_depth:.10g} {0.5 * g.palm_width:.10g}
                    {0.5 * g.palm_thickness:.10g}"/>
        {"".join(fingers)}
      </body>
    </body>
  </worldbody>
  <equality>
    <joint name="finger_coupling" joint1="finger_minus" joint2="finger_plus"
           polycoef="0 1 0 0 0" solref="{2.0 * timestep:.10g} 1"/>
  </equality>
  <actuator>
    {"    ".join(line + chr(10) for line in actuators)}
  </actuator>
</mujoco>
"""


def import_mujoco():
    """
    Return the ``mujoco`` module, imported on first use.

    Picks MuJoCo's headless EGL backend for pictures (``MUJOCO_GL=egl``) when the variable is
    unset and an EGL library is found; pictures fall back to matplotlib otherwise.
    """
    if 'mujoco' not in sys.modules and 'MUJOCO_GL' not in os.environ:
        if ctypes.util.find_library('EGL'):
            os.environ['MUJOCO_GL'] = 'egl'
    try:
        import mujoco  # lazy: an optional heavy dependency, imported by the physics check only
    except ImportError as error:
        raise ImportError('the physics check needs MuJoCo: pip install mujoco==4.0.1 (see '
                          'requirements.txt)') from error
    return mujoco


class SimModel:
    """
    A compiled MuJoCo model of one object and one gripper, with the ids the protocol needs.

    Parameters
    ----------
    pieces : sequence of (k_i, 3) float64 arrays, metres
        Convex collision pieces in the mesh frame.
    gripper : Gripper
        The gripper.
    mass_properties : MassProperties
        Object mass properties in the mesh frame.
    visual : tuple of ((n, 3) float64 metres, (m, 3) int64) or None
        Mesh drawn in pictures.
    timestep : float, seconds
        Simulation timestep.
    dynamics : HandDynamics, optional
        Hand masses and gains.
    pad_model, pad_grid, contacts_per_point :
        As for ``build_mjcf``.

    """

    def __init__(self, pieces, gripper, mass_properties, visual=None, timestep=0.001,
                 dynamics=None, pad_model='ellipsoid', pad_grid=DEFAULT_PAD_GRID,
                 contacts_per_point=1):
        """Compile the model (see the class docstring)."""
        mujoco = import_mujoco()
        self.mujoco = mujoco
        self.gripper = gripper
        self.dynamics = HandDynamics() if dynamics is None else dynamics
        self.mass_properties = mass_properties
        self.pad_model = pad_model
        self.pad_grid = tuple(int(n) for n in pad_grid)
        self.contacts_per_point = int(contacts_per_point)
        self.xml = build_mjcf(pieces, gripper, mass_properties, visual, timestep,
                              self.dynamics, pad_model, self.pad_grid, self.contacts_per_point)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        model = self.model
        body = mujoco.mjtObj.mjOBJ_BODY
        geom = mujoco.mjtObj.mjOBJ_GEOM
        self.object_body = mujoco.mj_name2id(model, body, 'object')
        self.carriage_body = mujoco.mj_name2id(model, body, 'carriage')
        self.hand_body = mujoco.mj_name2id(model, body, 'hand')
        #: The pad geoms of each finger, -y first: (1,) for the ellipsoid, (n,) for a grid.
        count = 1 if pad_model == 'ellipsoid' else self.pad_grid[0] * self.pad_grid[1]
        suffixes = [''] if pad_model == 'ellipsoid' else [str(k) for k in range(count)]
        self.pad_geoms = tuple(
            np.array([mujoco.mj_name2id(model, geom, f'{name}_pad{suffix}')
                      for suffix in suffixes])
            for name in ('finger_minus', 'finger_plus'))
        #: The finger box geoms, -y first (a contact on a box's inner face within the pad's
        #: footprint is a pad contact: see ``pad_footprint_contacts``).
        self.finger_geoms = tuple(mujoco.mj_name2id(model, geom, f'{name}_body')
                                  for name in ('finger_minus', 'finger_plus'))
        self.finger_bodies = tuple(mujoco.mj_name2id(model, body, name)
                                   for name in ('finger_minus', 'finger_plus'))
        self.object_geoms = np.flatnonzero(model.geom_bodyid == self.object_body)
        self.gripper_geoms = np.flatnonzero(np.isin(
            model.geom_bodyid, [mujoco.mj_name2id(model, body, name)
                                for name in ('hand', 'finger_minus', 'finger_plus')]))
        joint = mujoco.mjtObj.mjOBJ_JOINT
        self.hand_qpos = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, joint, name)]
                                   for name in GRIPPER_JOINTS])
        self.hand_dof = np.array([model.jnt_dofadr[mujoco.mj_name2id(model, joint, name)]
                                  for name in GRIPPER_JOINTS])
        self.finger_qpos = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, joint, name)]
                                     for name in ('finger_minus', 'finger_plus')])
        self.finger_dof = np.array([model.jnt_dofadr[mujoco.mj_name2id(model, joint, name)]
                                    for name in ('finger_minus', 'finger_plus')])
        actuator = mujoco.mjtObj.mjOBJ_ACTUATOR
        self.hand_actuators = np.array([mujoco.mj_name2id(model, actuator, name)
                                        for name in GRIPPER_JOINTS])
        self.finger_actuators = np.array([mujoco.mj_name2id(model, actuator, name)
                                          for name in ('finger_minus', 'finger_plus')])
        self.object_qpos = model.jnt_qposadr[mujoco.mj_name2id(model, joint, 'object')]
        self.stroke = 0.5 * (gripper.max_opening - gripper.min_opening)
        #: Largest extent of the object's collision pieces, metres.
        self.object_size = float(np.max(np.ptp(np.concatenate(pieces), axis=0)))

    def constraints_dropped(self):
        """
        Return whether MuJoCo dropped contacts or constraints since the data was last reset.

        MuJoCo only warns when its arena is too small for the contacts a step generates, and
        steps on without them; a trial that did is not a faithful one.
        """
        warning = self.mujoco.mjtWarning
        return any(int(self.data.warning[kind].number) > 0
                   for kind in (warning.mjWARN_CNSTRFULL, warning.mjWARN_CONTACTFULL))

    def set_contact(self, friction, torsional_length, grip_force):
        """
        Set the pad friction, torsional scale, grip force and pad softness of the next trial.

        Parameters
        ----------
        friction : float
            Sliding friction coefficient of the pads (and fingers, palm).
        torsional_length : float, metres
            e_n: the torsional friction coefficient is ``friction * torsional_length``
            (the ellipsoid pad; a grid pad has no torsional parameter and ignores it).
        grip_force : float, newtons
            Largest force of each finger actuator.

        Returns the pad stiffness used (N/m, the whole pad's) and whether it was capped.

        """
        model = self.model
        points = np.concatenate(self.pad_geoms)
        # The finger boxes carry the pad layer over their inner faces (the protocol counts a
        # contact there within the pad's footprint as the pad's touch): the pads' friction.
        layer = {int(g) for g in points} | {int(g) for g in self.finger_geoms}
        torsion = friction * torsional_length if self.pad_model == 'ellipsoid' else 0.0
        for geom in layer:
            model.geom_friction[geom] = (friction, torsion, friction * ROLLING_LENGTH)
        for geom in self.gripper_geoms:
            if int(geom) not in layer:
                model.geom_friction[geom] = (friction, 0.0, 0.0)
        finger = self.model.body_invweight0[self.finger_bodies[0], 0]
        inverse_mass = float(self.model.body_invweight0[self.object_body, 0] + finger)
        solref, solimp, stiffness, capped = pad_contact_parameters(
            self.gripper, inverse_mass, model.opt.timestep)
        for geom in self.gripper_geoms:
            model.geom_solref[geom] = solref
            model.geom_solimp[geom] = solimp
        if self.pad_model != 'ellipsoid':
            # Each point is the spring of its share of the pad's area.
            solref, solimp, stiffness, capped = pad_contact_parameters(
                self.gripper, inverse_mass, model.opt.timestep, len(self.pad_geoms[0]))
            for geom in points:
                model.geom_solref[geom] = solref
        for actuator in self.finger_actuators:
            model.actuator_forcerange[actuator] = (-grip_force, grip_force)
        return stiffness, capped
