"""Tests of the gripper model and its YAML presets."""

import dataclasses

import numpy as np
import pytest
from quadgrasp_core.errors import GripperError
from quadgrasp_core.gripper import DEFAULT_GRIPPER, Gripper, GRIPPER_PRESETS, load_gripper
from quadgrasp_core.gripper import gripper_rotation, gripper_rotations
from quadgrasp_core.presets import available_grippers
import yaml


def _values(**changes):
    values = load_gripper('franka_hand').to_dict()
    values.update(changes)
    return values


def test_presets_load_with_published_strokes():
    strokes = {'franka_hand': 0.080, 'robotiq_2f85': 0.085, 'robotiq_2f140': 0.140}
    assert set(GRIPPER_PRESETS) <= set(available_grippers())
    assert DEFAULT_GRIPPER in GRIPPER_PRESETS
    for name, stroke in strokes.items():
        gripper = load_gripper(name)
        assert gripper.name == name
        assert gripper.max_opening == pytest.approx(stroke)
        assert gripper.min_opening == 0.0
        assert gripper.indentation_depth == pytest.approx(0.002)
        assert gripper.palm_z == pytest.approx(gripper.pad_length / 2 - gripper.finger_depth)


def test_load_from_yaml_path(tmp_path):
    path = tmp_path / 'my_gripper.yaml'
    values = _values()
    del values['name']
    path.write_text(yaml.safe_dump(values))
    gripper = load_gripper(path)
    assert gripper.name == 'my_gripper'
    assert gripper.max_opening == pytest.approx(0.08)


def test_unknown_preset_names_the_available_ones():
    with pytest.raises(GripperError, match='robotiq_2f85'):
        load_gripper('no_such_gripper')


@pytest.mark.parametrize('field, value', [
    ('pad_width', -0.01), ('pad_width', 0.0), ('max_opening', float('nan')),
    ('finger_depth', float('inf')), ('friction_coefficient', -0.2), ('pad_stiffness', 0.0),
    ('max_grip_force', -1.0), ('palm_width', 85.0), ('min_opening', -0.001),
    ('indentation_depth', 0.05), ('pad_length', 'long'), ('min_grip_force', -1.0),
    ('min_grip_force', float('nan')),
])
def test_bad_values_name_the_field(field, value):
    with pytest.raises(GripperError, match=field):
        Gripper(**_values(**{field: value}))


def test_inconsistent_values_are_rejected():
    with pytest.raises(GripperError, match='min_opening'):
        Gripper(**_values(min_opening=0.09))
    with pytest.raises(GripperError, match='finger_width'):
        Gripper(**_values(pad_width=0.03))
    with pytest.raises(GripperError, match='finger_depth'):
        Gripper(**_values(pad_length=0.06))
    with pytest.raises(GripperError, match='min_grip_force'):
        Gripper(**_values(min_grip_force=2.0 * _values()['max_grip_force']))


def test_missing_and_unknown_fields_in_yaml(tmp_path):
    values = _values()
    del values['pad_width']
    path = tmp_path / 'broken.yaml'
    path.write_text(yaml.safe_dump(values))
    with pytest.raises(GripperError, match='pad_width'):
        load_gripper(path)
    values = _values(colour='red')
    path.write_text(yaml.safe_dump(values))
    with pytest.raises(GripperError, match='colour'):
        load_gripper(path)
    path.write_text('[1, 2')
    with pytest.raises(GripperError, match='cannot read'):
        load_gripper(path)


def test_with_overrides_keeps_non_positive_values():
    gripper = load_gripper('robotiq_2f85')
    same = gripper.with_overrides(max_opening=0.0, pad_width=-1.0, finger_depth=None)
    assert same == gripper
    changed = gripper.with_overrides(max_opening=0.05, friction_coefficient=0.8)
    assert changed.max_opening == pytest.approx(0.05)
    assert changed.friction_coefficient == pytest.approx(0.8)
    assert changed.pad_width == gripper.pad_width
    with pytest.raises(dataclasses.FrozenInstanceError):
        changed.max_opening = 0.1
    with pytest.raises(GripperError, match='pad_width'):
        gripper.with_overrides(pad_width=0.5)
    with pytest.raises(GripperError, match='colour'):
        gripper.with_overrides(colour=1.0)
    with pytest.raises(GripperError, match='NaN'):
        gripper.with_overrides(max_opening=float('nan'))


def test_gripper_rotations_are_right_handed_frames_equal_to_gripper_rotation_row_by_row():
    rng = np.random.default_rng(11)
    closings = rng.normal(size=(200, 3))
    closings /= np.linalg.norm(closings, axis=1)[:, None]
    approaches = np.cross(closings, rng.normal(size=(200, 3)))
    approaches /= np.linalg.norm(approaches, axis=1)[:, None]
    frames = gripper_rotations(closings, approaches)
    assert frames.shape == (200, 3, 3)
    np.testing.assert_allclose(frames[:, :, 0], np.cross(closings, approaches), atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)
    for i in range(200):
        assert np.array_equal(frames[i], gripper_rotation(closings[i], approaches[i]))
    with pytest.raises(ValueError, match='orthogonal unit'):
        gripper_rotations(closings, closings)
    with pytest.raises(ValueError, match='shape'):
        gripper_rotations(closings, approaches[:3])
