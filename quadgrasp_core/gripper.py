"""
Parallel-jaw gripper model: dimensions, pad material, presets loaded from YAML.

Gripper frame (the convention of ``PlanGrasps.srv``): the origin lies midway between the pad
centres, +z is the approach direction (palm towards object), +y the closing direction, and
x = y cross z. The geometry used by the collision checks (``collision.py``):

- Pads: rectangles ``pad_width`` along x by ``pad_length`` along z, centred on
  (0, -+opening/2, 0); the pad at -y faces +y. The pad face is flush with the inner face of its
  finger and its far edge is flush with the fingertip, so the fingertip lies at
  z = +pad_length / 2.
- Fingers: boxes ``finger_width`` (x) by ``finger_thickness`` (y, pad included) by
  ``finger_depth`` (z, from the palm face to the fingertip) behind each pad.
- Palm: a box ``palm_depth`` (x) by ``palm_width`` (y, the direction the fingers travel in) by
  ``palm_thickness`` (z) whose face towards the object lies at z = pad_length/2 - finger_depth.

Presets live in ``config/grippers/<name>.yaml`` (one mapping of the field names below, SI
units). ``load_gripper`` looks them up in the directories of ``gripper_dirs()``; callers that
know better (the ROS node with its package share directory) pass their own directories.
"""

import dataclasses
import math
import os
import pathlib

import numpy as np
from quadgrasp_core.errors import GripperError
from quadgrasp_core.presets import available_grippers, gripper_dirs
import yaml

#: Names of the presets shipped in ``config/grippers``.
GRIPPER_PRESETS = ('franka_hand', 'robotiq_2f85', 'robotiq_2f140')
#: Preset used when nothing else is asked for (the node's default ``gripper`` parameter).
DEFAULT_GRIPPER = 'robotiq_2f85'

# Upper bounds that catch unit mistakes (millimetres given as metres and the like). A value
# beyond these is rejected with a message naming the field.
_MAX_LENGTH = 2.0  # m: no parallel gripper is two metres wide
_MAX_FRICTION = 5.0  # dimensionless: rubber on rubber is about 1-2
_MAX_STIFFNESS = 1.0e13  # Pa/m: a 1 mm layer of steel; anything stiffer is no soft pad
_MAX_FORCE = 1.0e5  # N


@dataclasses.dataclass(frozen=True)
class GripperField:
    """One numeric field of ``Gripper``: its unit, upper bound and meaning (defined once)."""

    name: str
    unit: str
    upper: float
    description: str


#: Every numeric field of ``Gripper``, in declaration order: the one list behind the node's
#: ``gripper_overrides.*`` parameters, the request overrides of ``PlanGrasps.srv``, the preset
#: YAML files and the validation below (a test checks that they agree).
GRIPPER_FIELDS = (
    GripperField('min_opening', 'm', _MAX_LENGTH, 'smallest distance between the pad faces'),
    GripperField('max_opening', 'm', _MAX_LENGTH, 'largest distance between the pad faces'),
    GripperField('pad_width', 'm', _MAX_LENGTH, 'pad extent across the finger (gripper x)'),
    GripperField('pad_length', 'm', _MAX_LENGTH, 'pad extent along the approach (gripper z)'),
    GripperField('finger_depth', 'm', _MAX_LENGTH,
                 'finger length from the palm face to the fingertip along z'),
    GripperField('finger_thickness', 'm', _MAX_LENGTH,
                 'finger thickness along the closing axis, pad included'),
    GripperField('finger_width', 'm', _MAX_LENGTH, 'finger extent along x'),
    GripperField('palm_width', 'm', _MAX_LENGTH, 'palm extent along the closing axis'),
    GripperField('palm_depth', 'm', _MAX_LENGTH, 'palm extent along x'),
    GripperField('palm_thickness', 'm', _MAX_LENGTH, 'palm extent along z'),
    GripperField('friction_coefficient', 'dimensionless', _MAX_FRICTION,
                 'Coulomb friction between pad and object'),
    GripperField('indentation_depth', 'm', _MAX_LENGTH,
                 'depth the pads are pressed into the surface'),
    GripperField('pad_stiffness', 'Pa/m', _MAX_STIFFNESS,
                 'Winkler modulus of the pad: pressure per metre of penetration'),
    GripperField('min_grip_force', 'N', _MAX_FORCE,
                 'least force the gripper can be set to squeeze with (0: any)'),
    GripperField('max_grip_force', 'N', _MAX_FORCE, 'largest force the gripper squeezes with'),
    GripperField('grip_force', 'N', _MAX_FORCE,
                 'force per finger the robot closes with (at most max_grip_force)'),
    GripperField('pregrasp_clearance', 'm', _MAX_LENGTH,
                 'extra opening per side on the approach: open to width + 2 x this'),
    GripperField('support_clearance', 'm', _MAX_LENGTH,
                 'least distance of any gripper part above the support plane'),
)

_LENGTH_FIELDS = tuple(field.name for field in GRIPPER_FIELDS
                       if field.unit == 'm' and field.name not in ('min_opening',
                                                                   'pregrasp_clearance',
                                                                   'support_clearance'))


@dataclasses.dataclass(frozen=True)
class Gripper:
    """
    A parallel-jaw gripper with soft planar pads (all values SI, validated on creation).

    Attributes
    ----------
    name : str
        Preset or user name.
    min_opening, max_opening : float, metres
        Range of the distance between the pad faces.
    pad_width : float, metres
        Pad extent across the finger (gripper x).
    pad_length : float, metres
        Pad extent along the approach axis (gripper z).
    finger_depth : float, metres
        Finger length from the palm face to the fingertip along z.
    finger_thickness : float, metres
        Finger thickness along the closing axis, pad included.
    finger_width : float, metres
        Finger extent along x (at least ``pad_width``).
    palm_width : float, metres
        Palm extent along the closing axis y (at least ``max_opening``).
    palm_depth : float, metres
        Palm extent along x.
    palm_thickness : float, metres
        Palm extent along z (only the part near the fingers matters for collisions).
    friction_coefficient : float
        Coulomb friction between pad and object, dimensionless.
    indentation_depth : float, metres
        Depth the pads are pressed into the surface (the paper uses 0.002).
    pad_stiffness : float, Pa/m
        Winkler foundation modulus of the pad: pressure per metre of local penetration.
    min_grip_force : float, newtons
        Least force the gripper can be set to squeeze with (the preset's published range; 0:
        any): the recommended grip force of a grasp is at least this.
    max_grip_force : float, newtons
        Largest force the gripper can squeeze with (the preset's published limit).
    grip_force : float, newtons
        Normal force per finger the robot closes with: grasps that need more to hold the
        object's weight are rejected (``rejected_grip_force``). At most ``max_grip_force``.
    pregrasp_clearance : float, metres
        The gripper approaches open to the grasp width plus twice this (a grasp needs
        ``width + 2 * pregrasp_clearance <= max_opening``: the stroke margin).
    support_clearance : float, metres
        Least distance every gripper part keeps above the support plane, along the whole
        approach.

    """

    name: str
    min_opening: float
    max_opening: float
    pad_width: float
    pad_length: float
    finger_depth: float
    finger_thickness: float
    finger_width: float
    palm_width: float
    palm_depth: float
    palm_thickness: float
    friction_coefficient: float
    indentation_depth: float = 0.002
    pad_stiffness: float = 2.5e8
    min_grip_force: float = 0.0
    max_grip_force: float = 100.0
    grip_force: float = 10.0
    pregrasp_clearance: float = 0.005
    support_clearance: float = 0.005

    def __post_init__(self):
        """Validate every field; raise ``GripperError`` naming the field and the bad value."""
        if not isinstance(self.name, str) or not self.name:
            raise GripperError(f'gripper name must be a non-empty string, got {self.name!r}')
        for field in dataclasses.fields(self):
            if field.name == 'name':
                continue
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise GripperError(
                    f'gripper {self.name!r}: {field.name} must be a number, got {value!r}')
            if not math.isfinite(value):
                raise GripperError(
                    f'gripper {self.name!r}: {field.name} must be finite, got {value!r}')
            object.__setattr__(self, field.name, float(value))
        if self.min_opening < 0.0:
            raise GripperError(
                f'gripper {self.name!r}: min_opening must be >= 0 m, got {self.min_opening!r}')
        for name in _LENGTH_FIELDS:
            value = getattr(self, name)
            if not 0.0 < value <= _MAX_LENGTH:
                raise GripperError(
                    f'gripper {self.name!r}: {name} must be in (0, {_MAX_LENGTH}] m '
                    f'(metres, not millimetres), got {value!r}')
        if self.min_opening >= self.max_opening:
            raise GripperError(
                f'gripper {self.name!r}: min_opening ({self.min_opening!r} m) must be smaller '
                f'than max_opening ({self.max_opening!r} m)')
        if self.finger_width < self.pad_width:
            raise GripperError(
                f'gripper {self.name!r}: finger_width ({self.finger_width!r} m) must be at '
                f'least pad_width ({self.pad_width!r} m)')
        if self.finger_depth < self.pad_length:
            raise GripperError(
                f'gripper {self.name!r}: finger_depth ({self.finger_depth!r} m) must be at '
                f'least pad_length ({self.pad_length!r} m)')
        if self.palm_width < self.max_opening:
            raise GripperError(
                f'gripper {self.name!r}: palm_width ({self.palm_width!r} m) must be at least '
                f'max_opening ({self.max_opening!r} m): the fingers travel on the palm')
        half_pad = 0.5 * min(self.pad_width, self.pad_length)
        if self.indentation_depth >= half_pad:
            raise GripperError(
                f'gripper {self.name!r}: indentation_depth ({self.indentation_depth!r} m) must '
                f'be smaller than half the smaller pad side ({half_pad!r} m)')
        if 2.0 * self.indentation_depth >= self.max_opening - self.min_opening:
            raise GripperError(
                f'gripper {self.name!r}: indentation_depth ({self.indentation_depth!r} m) '
                'leaves no usable opening range')
        if not 0.0 < self.friction_coefficient <= _MAX_FRICTION:
            raise GripperError(
                f'gripper {self.name!r}: friction_coefficient must be in (0, {_MAX_FRICTION}], '
                f'got {self.friction_coefficient!r}')
        if not 0.0 < self.pad_stiffness <= _MAX_STIFFNESS:
            raise GripperError(
                f'gripper {self.name!r}: pad_stiffness must be in (0, {_MAX_STIFFNESS:g}] Pa/m, '
                f'got {self.pad_stiffness!r}')
        if not 0.0 < self.max_grip_force <= _MAX_FORCE:
            raise GripperError(
                f'gripper {self.name!r}: max_grip_force must be in (0, {_MAX_FORCE:g}] N, '
                f'got {self.max_grip_force!r}')
        if not 0.0 <= self.min_grip_force <= self.max_grip_force:
            raise GripperError(
                f'gripper {self.name!r}: min_grip_force must be in [0, max_grip_force = '
                f'{self.max_grip_force:g}] N, got {self.min_grip_force!r}')
        if not 0.0 < self.grip_force <= self.max_grip_force:
            raise GripperError(
                f'gripper {self.name!r}: grip_force must be in (0, max_grip_force = '
                f'{self.max_grip_force:g}] N, got {self.grip_force!r}')
        for name in ('pregrasp_clearance', 'support_clearance'):
            value = getattr(self, name)
            if not 0.0 <= value <= _MAX_LENGTH:
                raise GripperError(
                    f'gripper {self.name!r}: {name} must be in [0, {_MAX_LENGTH}] m (metres, '
                    f'not millimetres), got {value!r}')

    @property
    def fingertip_z(self):
        """Return the z of the fingertips in the gripper frame, metres."""
        return 0.5 * self.pad_length

    @property
    def palm_z(self):
        """Return the z of the palm face (towards the object) in the gripper frame, metres."""
        return 0.5 * self.pad_length - self.finger_depth

    def with_overrides(self, **values):
        """
        Return a copy with some fields replaced; values <= 0 (or None) keep the current one.

        Raises ``GripperError`` for an unknown field name, and for a combination the
        validation of the new gripper rejects (e.g. a pad wider than its finger).
        """
        names = {field.name for field in dataclasses.fields(self)}
        changes = {}
        for key, value in values.items():
            if key not in names or key == 'name':
                raise GripperError(
                    f'unknown gripper override {key!r}; known: {sorted(names - {"name"})}')
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise GripperError(f'gripper override {key} must be a number, got {value!r}')
            if math.isnan(value):
                raise GripperError(f'gripper override {key} must not be NaN')
            if value <= 0.0:
                continue
            changes[key] = float(value)
        if not changes:
            return self
        return dataclasses.replace(self, **changes)

    def to_dict(self):
        """Return the fields as a plain dict (the YAML preset format)."""
        return dataclasses.asdict(self)


def gripper_from_dict(values, name=None):
    """
    Return a ``Gripper`` from a mapping of field names to values (SI).

    ``name`` is used when the mapping has no ``name`` entry. Raises ``GripperError`` for
    missing or unknown fields and for bad values.
    """
    if not isinstance(values, dict):
        raise GripperError(f'gripper description must be a mapping, got {type(values).__name__}')
    values = dict(values)
    if 'name' not in values:
        if name is None:
            raise GripperError('gripper description has no name')
        values['name'] = name
    fields = {field.name: field for field in dataclasses.fields(Gripper)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise GripperError(f'gripper {values["name"]!r}: unknown fields {unknown}')
    missing = sorted(
        key for key, field in fields.items()
        if key not in values and field.default is dataclasses.MISSING)
    if missing:
        raise GripperError(f'gripper {values["name"]!r}: missing fields {missing}')
    return Gripper(**values)


def load_preset_document(name_or_path, dirs=None):
    """
    Return ``(path, document)`` of a preset name or YAML file path (the file's mapping).

    The lookup of ``load_gripper``; ``end_effector.load_end_effector`` reads the same file.
    Raises ``GripperError`` when no such preset or file exists or it cannot be read.
    """
    text = os.fspath(name_or_path)
    if not text:
        raise GripperError('gripper name must not be empty')
    path = pathlib.Path(text)
    looks_like_path = path.suffix in ('.yaml', '.yml') or os.sep in text
    if not looks_like_path:
        search = gripper_dirs() if dirs is None else [pathlib.Path(d) for d in dirs]
        for directory in search:
            candidate = directory / f'{text}.yaml'
            if candidate.is_file():
                path = candidate
                break
        else:
            raise GripperError(
                f'unknown gripper preset {text!r}; available: {available_grippers(search)} '
                f'(searched {[str(d) for d in search]}), or give a YAML file path')
    if not path.is_file():
        raise GripperError(f'gripper file {str(path)!r} does not exist')
    try:
        with open(path, encoding='utf-8') as stream:
            return path, yaml.safe_load(stream)
    except (OSError, yaml.YAMLError) as error:
        raise GripperError(f'cannot read gripper file {str(path)!r}: {error}') from error


def load_gripper(name_or_path=DEFAULT_GRIPPER, dirs=None):
    """
    Return the gripper of a preset name or of a YAML file path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A preset name (``'robotiq_2f85'``) looked up as ``<name>.yaml`` in ``dirs``, or the
        path of a YAML file with the fields of ``Gripper`` (and optionally an
        ``end_effector`` mapping, read by ``end_effector.load_end_effector``).
    dirs : sequence of path-like, optional
        Directories to search for presets; default ``gripper_dirs()``.

    Raises ``GripperError`` when no such preset or file exists or its content is invalid.

    """
    path, values = load_preset_document(name_or_path, dirs)
    if isinstance(values, dict):
        values = {key: value for key, value in values.items() if key != 'end_effector'}
    return gripper_from_dict(values, name=path.stem)


def gripper_rotation(closing, approach):
    """
    Return the rotation whose columns are x = y cross z, y = closing, z = approach.

    ``closing``, ``approach`` : (3,) float64, unit, orthogonal. Raises ``ValueError`` when
    they are not (within 1e-6).
    """
    y = np.ascontiguousarray(closing, dtype=np.float64)
    z = np.ascontiguousarray(approach, dtype=np.float64)
    if y.shape != (3,) or z.shape != (3,):
        raise ValueError(f'closing and approach must have shape (3,), got {y.shape}, {z.shape}')
    # (The norms as ``np.linalg.norm`` computes them, sqrt(v . v) of contiguous v; Python
    # floats from here: a few times faster than small-array operations, the same products.)
    if (abs(math.sqrt(y.dot(y)) - 1.0) > 1e-6 or abs(math.sqrt(z.dot(z)) - 1.0) > 1e-6
            or abs(float(y @ z)) > 1e-6):
        raise ValueError('closing and approach must be orthogonal unit vectors')
    (y0, y1, y2), (z0, z1, z2) = y.tolist(), z.tolist()
    return np.array([[y1 * z2 - y2 * z1, y0, z0], [y2 * z0 - y0 * z2, y1, z1],
                     [y0 * z1 - y1 * z0, y2, z2]])


def gripper_rotations(closings, approaches):
    """
    Return ``gripper_rotation`` of every row: (n, 3, 3) float64, the same numbers.

    ``closings``, ``approaches`` : (n, 3) float64, unit, orthogonal row by row. Raises
    ``ValueError`` when they are not (within 1e-6).
    """
    y = np.asarray(closings, dtype=np.float64)
    z = np.asarray(approaches, dtype=np.float64)
    if y.ndim != 2 or y.shape[1:] != (3,) or z.shape != y.shape:
        raise ValueError(f'closings and approaches must have one shape (n, 3), got {y.shape}, '
                         f'{z.shape}')
    if (np.any(np.abs(np.linalg.norm(y, axis=1) - 1.0) > 1e-6)
            or np.any(np.abs(np.linalg.norm(z, axis=1) - 1.0) > 1e-6)
            or np.any(np.abs(np.einsum('ij,ij->i', y, z)) > 1e-6)):
        raise ValueError('closings and approaches must be orthogonal unit vectors, row by row')
    x = np.stack([y[:, 1] * z[:, 2] - y[:, 2] * z[:, 1], y[:, 2] * z[:, 0] - y[:, 0] * z[:, 2],
                  y[:, 0] * z[:, 1] - y[:, 1] * z[:, 0]], axis=1)
    return np.stack([x, y, z], axis=2)
