"""
The end effector as MoveIt sees it: parent link, TCP transform and finger joints of a preset.

``EndEffector`` links the planner's gripper frame (the tool centre point, ``gripper.py``) to
what a robot plans for: ``parent_link`` (whose pose ``moveit_msgs/Grasp.grasp_pose`` gives),
``tcp_translation`` (3,) m and ``tcp_quaternion`` (4,) ``(x, y, z, w)``, the pose of the TCP in
the parent link (``p_parent = R_tcp @ p_gripper + t_tcp``; ``tcp_to_parent`` in preset files and
node parameters), ``finger_joints`` with ``position = offset + scale * w`` per joint (w the
opening between the pad faces, m; position m or rad), and ``assumed`` (values no published
source gives). Presets store it under ``end_effector:`` in ``config/grippers/<name>.yaml``. No
ROS here (``msg_adapters.moveit`` builds the messages). Frames and presets: ``docs/moveit.md``,
"Frames" and "End effectors of the presets".
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.gripper import load_preset_document

#: Key of the end-effector mapping in a preset YAML file.
END_EFFECTOR_KEY = 'end_effector'
#: Largest accepted TCP offset, m: catches millimetres given as metres.
_MAX_TCP_OFFSET = 2.0
#: Quaternions whose norm differs from 1 by more than this are refused (not silently scaled).
_QUATERNION_NORM_TOLERANCE = 1e-3


def _rotation_of(quaternion):
    """Return the (3, 3) rotation of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = quaternion
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)]])


def _numbers(name, values, count=None):
    """Return a tuple of finite floats, ParameterError naming ``name`` otherwise."""
    try:
        items = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ParameterError(f'end_effector.{name} must be numbers, got {values!r}') from None
    if count is not None and len(items) != count:
        raise ParameterError(
            f'end_effector.{name} must have {count} numbers, got {len(items)}: {values!r}')
    if not all(math.isfinite(v) for v in items):
        raise ParameterError(f'end_effector.{name} must be finite, got {values!r}')
    return items


@dataclasses.dataclass(frozen=True)
class EndEffector:
    """
    Parent link, TCP pose and finger joints of a gripper (validated on creation).

    Attributes
    ----------
    parent_link : str
        Link whose pose a ``moveit_msgs/Grasp`` gives; '' when unknown (the grasp pose is then
        the TCP's).
    tcp_translation : (3,) tuple of float, metres
        Origin of the gripper frame in the parent link frame.
    tcp_quaternion : (4,) tuple of float
        Orientation ``(x, y, z, w)`` of the gripper frame in the parent link frame (unit).
    finger_joints : tuple of str
        Names of the finger joints a posture sets (empty: no posture).
    joint_offsets : tuple of float
        Position of each joint at width 0 (m for prismatic, rad for revolute joints).
    joint_scales : tuple of float
        Change of each joint position per metre of opening width (m/m or rad/m); not 0.
    assumed : tuple of str
        Which values no published source gives (free text, one item each).

    """

    parent_link: str = ''
    tcp_translation: tuple = (0.0, 0.0, 0.0)
    tcp_quaternion: tuple = (0.0, 0.0, 0.0, 1.0)
    finger_joints: tuple = ()
    joint_offsets: tuple = ()
    joint_scales: tuple = ()
    assumed: tuple = ()

    def __post_init__(self):
        """Validate the fields; raise ``ParameterError`` naming the field."""
        if not isinstance(self.parent_link, str):
            raise ParameterError(
                f'end_effector.parent_link must be a string, got {self.parent_link!r}')
        translation = _numbers('tcp_to_parent translation', self.tcp_translation, 3)
        if max(abs(v) for v in translation) > _MAX_TCP_OFFSET:
            raise ParameterError(
                f'end_effector.tcp_to_parent translation {list(translation)} is more than '
                f'{_MAX_TCP_OFFSET} m from the parent link (metres, not millimetres)')
        quaternion = np.array(_numbers('tcp_to_parent quaternion', self.tcp_quaternion, 4))
        norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > _QUATERNION_NORM_TOLERANCE:
            raise ParameterError(
                f'end_effector.tcp_to_parent quaternion {quaternion.tolist()} (x, y, z, w) '
                f'must be a unit quaternion, its norm is {norm:g}')
        names = tuple(self.finger_joints)
        if not all(isinstance(n, str) and n for n in names):
            raise ParameterError(
                f'end_effector.finger_joints must be non-empty names, got {list(names)}')
        offsets = _numbers('joint_offsets', self.joint_offsets, len(names))
        scales = _numbers('joint_scales', self.joint_scales, len(names))
        if any(s == 0.0 for s in scales):
            raise ParameterError(
                f'end_effector.joint_scales must not be 0 (position per metre of width), got '
                f'{list(scales)}')
        object.__setattr__(self, 'tcp_translation', translation)
        object.__setattr__(self, 'tcp_quaternion', tuple((quaternion / norm).tolist()))
        object.__setattr__(self, 'finger_joints', names)
        object.__setattr__(self, 'joint_offsets', offsets)
        object.__setattr__(self, 'joint_scales', scales)
        object.__setattr__(self, 'assumed', tuple(str(a) for a in self.assumed))

    @property
    def tcp_rotation(self):
        """Return the (3, 3) rotation of the gripper frame in the parent link frame."""
        return _rotation_of(self.tcp_quaternion)

    @property
    def tcp_to_parent(self):
        """Return the (4, 4) homogeneous transform of TCP coordinates to parent coordinates."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.tcp_rotation
        matrix[:3, 3] = self.tcp_translation
        return matrix

    def parent_poses(self, positions, rotations):
        """
        Return the parent link poses of gripper (TCP) poses, vectorised.

        Parameters
        ----------
        positions : (k, 3) float64, metres
            Gripper frame origins in some frame F.
        rotations : (k, 3, 3) float64
            Gripper frame axes (columns x, y, z) in F.

        Returns
        -------
        positions : (k, 3) float64, metres
            Parent link origins in F: ``p - R R_tcp^T t_tcp``.
        rotations : (k, 3, 3) float64
            Parent link axes in F: ``R R_tcp^T``.

        """
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        parent_rotations = rotations @ self.tcp_rotation.T
        parent_positions = positions - parent_rotations @ np.asarray(self.tcp_translation)
        return parent_positions, parent_rotations

    def joint_positions(self, widths):
        """
        Return the finger joint positions of opening widths.

        Parameters
        ----------
        widths : (k,) float64, metres
            Distances between the pad faces.

        Returns
        -------
        (k, j) float64
            One row per width, one column per ``finger_joints`` entry (m or rad).

        """
        widths = np.asarray(widths, dtype=np.float64).reshape(-1, 1)
        return np.asarray(self.joint_offsets) + np.asarray(self.joint_scales) * widths

    def widths(self, positions):
        """
        Return the opening widths of finger joint positions (the inverse of ``joint_positions``).

        Parameters
        ----------
        positions : (k, j) float64
            Joint positions, columns in ``finger_joints`` order.

        Returns
        -------
        (k,) float64, metres
            The mean over the joints of each joint's width (equal for consistent positions).

        """
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, len(self.finger_joints))
        if not self.finger_joints:
            return np.zeros(len(positions))
        per_joint = (positions - np.asarray(self.joint_offsets)) / np.asarray(self.joint_scales)
        return per_joint.mean(axis=1)

    def with_overrides(self, parent_link='', tcp_to_parent=(), finger_joints=(),
                       joint_map=()):
        """
        Return a copy with the node parameters' values replacing the preset's.

        Parameters
        ----------
        parent_link : str
            '' keeps the preset's.
        tcp_to_parent : sequence of 7 float
            ``[x, y, z, qx, qy, qz, qw]``; empty or all zero keeps the preset's.
        finger_joints : sequence of str
            Empty keeps the preset's names (and then needs no ``joint_map``).
        joint_map : sequence of float
            ``[offset_1, scale_1, offset_2, scale_2, ...]`` per finger joint; empty or all zero
            keeps the preset's.

        Raises ``ParameterError`` for bad values (naming the parameter).

        """
        changes = {}
        if parent_link:
            changes['parent_link'] = str(parent_link)
        tcp = _numbers('tcp_to_parent', tcp_to_parent)
        if any(tcp):
            if len(tcp) != 7:
                raise ParameterError(
                    f'end_effector.tcp_to_parent must be [x, y, z, qx, qy, qz, qw] (7 numbers), '
                    f'got {list(tcp)}')
            changes['tcp_translation'], changes['tcp_quaternion'] = tcp[:3], tcp[3:]
        names = tuple(n.strip() for n in finger_joints if n.strip())
        mapping = _numbers('joint_map', joint_map)
        if names:
            changes['finger_joints'] = names
        if any(mapping):
            count = len(names or self.finger_joints)
            if len(mapping) != 2 * count:
                raise ParameterError(
                    f'end_effector.joint_map must hold an offset and a scale per finger joint '
                    f'({2 * count} numbers for {count} joints), got {list(mapping)}')
            changes['joint_offsets'], changes['joint_scales'] = mapping[0::2], mapping[1::2]
        elif names and len(names) != len(self.finger_joints):
            raise ParameterError(
                f'end_effector.finger_joints names {len(names)} joints, the preset maps '
                f'{len(self.finger_joints)}: set end_effector.joint_map as well')
        if not changes:
            return self
        return dataclasses.replace(self, **changes)


def end_effector_from_dict(values, name='?'):
    """
    Return the ``EndEffector`` of a preset's ``end_effector`` mapping.

    ``tcp_to_parent`` is a mapping ``{translation: [3], quaternion: [4]}`` or a list of 7
    numbers. Raises ``ParameterError`` for unknown keys or bad values (naming the preset).
    """
    if not isinstance(values, dict):
        raise ParameterError(
            f'gripper {name!r}: end_effector must be a mapping, got {type(values).__name__}')
    known = {'parent_link', 'tcp_to_parent', 'finger_joints', 'joint_offsets', 'joint_scales',
             'assumed'}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ParameterError(f'gripper {name!r}: unknown end_effector keys {unknown}; known: '
                             f'{sorted(known)}')
    tcp = values.get('tcp_to_parent', {}) or {}
    if isinstance(tcp, dict):
        translation = tcp.get('translation', (0.0, 0.0, 0.0))
        quaternion = tcp.get('quaternion', (0.0, 0.0, 0.0, 1.0))
    else:
        tcp = list(tcp)
        translation, quaternion = tcp[:3], tcp[3:]
    try:
        return EndEffector(
            parent_link=str(values.get('parent_link', '') or ''),
            tcp_translation=tuple(translation), tcp_quaternion=tuple(quaternion),
            finger_joints=tuple(values.get('finger_joints', ()) or ()),
            joint_offsets=tuple(values.get('joint_offsets', ()) or ()),
            joint_scales=tuple(values.get('joint_scales', ()) or ()),
            assumed=tuple(values.get('assumed', ()) or ()))
    except ParameterError as exc:
        raise ParameterError(f'gripper {name!r}: {exc}') from None


def load_end_effector(name_or_path, dirs=None):
    """
    Return the ``EndEffector`` of a gripper preset name or YAML path.

    A preset without an ``end_effector`` mapping gives ``EndEffector()`` (no parent link: the
    grasp pose is the TCP's; no finger joints). Raises ``GripperError`` when the preset does
    not exist (as ``gripper.load_gripper``) and ``ParameterError`` for a bad mapping.
    """
    path, document = load_preset_document(name_or_path, dirs)
    values = document.get(END_EFFECTOR_KEY) if isinstance(document, dict) else None
    if values is None:
        return EndEffector(assumed=('no end_effector in the preset: grasp poses are TCP poses',))
    return end_effector_from_dict(values, name=path.stem)
