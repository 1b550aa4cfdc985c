"""Tests of the grasp_planner node's parameters: declarations, the YAML file, validation."""

import dataclasses
import math

from msg_adapters.services import REQUEST_GRIPPER_FIELDS
import pytest
from quadgrasp_core.decomposition import DecompositionParams
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.rejections import Rejection
from quadgrasp_core.gripper import DEFAULT_GRIPPER
from quadgrasp_core.gripper import Gripper
from quadgrasp_core.gripper import GRIPPER_FIELDS
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.serving.parameters import parameter_specs
from quadgrasp_core.serving.requests import Outcome
from quadgrasp_ros.grasp_planner import GraspPlannerNode
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
import yaml


def _flatten(mapping, prefix=''):
    """Return {'a.b': value} for a nested mapping {'a': {'b': value}}."""
    flat = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_yaml_defaults_equal_the_declared_defaults(repo_root):
    with open(repo_root / 'config' / 'grasp_planner.yaml') as stream:
        document = yaml.safe_load(stream)
    values = _flatten(document['/grasp_planner']['ros__parameters'])
    specs = {spec.name: spec.default for spec in parameter_specs()}
    assert values == specs
    for name, value in values.items():
        assert type(value) is type(specs[name]), name  # floats written as floats


def test_core_defaults_equal_the_shipped_yaml(repo_root):
    # The YAML file is written by hand: the core's dataclass defaults must agree with it.
    with open(repo_root / 'config' / 'grasp_planner.yaml') as stream:
        values = _flatten(yaml.safe_load(stream)['/grasp_planner']['ros__parameters'])
    plan = PlanParams()
    decomposition = DecompositionParams()
    assert values['gripper'] == DEFAULT_GRIPPER
    for name in ('max_grasps', 'min_quality', 'max_curvature', 'metric', 'contact_model',
                 'e_n_model', 'contact_depth', 'friction_edges'):
        assert values[name] == getattr(plan, name), name
    for name in ('fit_tolerance', 'plane_tolerance', 'hierarchy_factor', 'plane_skip'):
        assert values[f'decomposition.{name}'] == getattr(decomposition, name), name


def _srv_fields(repo_root):
    """Return (request field names, response field names, constants) of PlanGrasps.srv."""
    text = (repo_root / 'quadgrasp_interfaces' / 'srv' / 'PlanGrasps.srv').read_text()
    request_text, response_text = text.split('\n---\n')

    def fields(part):
        names, constants = [], {}
        for line in part.splitlines():
            line = line.split('#', 1)[0].strip()
            if not line:
                continue
            kind, rest = line.split(None, 1)
            if '=' in rest:
                name, value = (s.strip() for s in rest.split('=', 1))
                constants[name] = int(value)
            else:
                names.append(rest.strip())
        return names, constants
    request, _ = fields(request_text)
    response, constants = fields(response_text)
    return request, response, constants


def test_one_list_of_gripper_fields_behind_params_yaml_presets_and_srv(repo_root):
    fields = [field.name for field in GRIPPER_FIELDS]
    assert fields == [f.name for f in dataclasses.fields(Gripper)][1:]
    specs = [spec.name for spec in parameter_specs() if spec.name.startswith('gripper_overrides.')]
    assert specs == [f'gripper_overrides.{name}' for name in fields]
    with open(repo_root / 'config' / 'grasp_planner.yaml') as stream:
        document = yaml.safe_load(stream)['/grasp_planner']['ros__parameters']
    assert list(document['gripper_overrides']) == fields
    for preset in (repo_root / 'config' / 'grippers').glob('*.yaml'):
        values = yaml.safe_load(preset.read_text())
        assert set(values) - {'end_effector'} == {'name', *fields}, preset.name
    request, _, _ = _srv_fields(repo_root)
    srv_overrides = [name for name in request if name in fields]
    assert srv_overrides == list(REQUEST_GRIPPER_FIELDS)
    for field in GRIPPER_FIELDS:  # the node parameter's bound is the gripper's own bound
        spec = next(s for s in parameter_specs() if s.name == f'gripper_overrides.{field.name}')
        assert spec.maximum == field.upper


def test_srv_counters_and_result_codes_follow_the_core_lists(repo_root):
    _, response, constants = _srv_fields(repo_root)
    counters = [name for name in response if name.startswith('rejected_')]
    assert counters == [reason.value for reason in Rejection]
    codes = {name[len('RESULT_'):]: value for name, value in constants.items()
             if name.startswith('RESULT_')}
    assert codes == {outcome.name: int(outcome) for outcome in Outcome}


def test_descriptors_have_descriptions_and_ranges(context):
    node = GraspPlannerNode(context=context)
    try:
        for spec in parameter_specs():
            descriptor = node.describe_parameter(spec.name)
            assert descriptor.description, spec.name
            if descriptor.type == ParameterType.PARAMETER_DOUBLE and spec.minimum is not None:
                (fp_range,) = descriptor.floating_point_range
                assert fp_range.step == 0.0
                assert fp_range.from_value <= spec.default <= fp_range.to_value
            if descriptor.type == ParameterType.PARAMETER_INTEGER and spec.minimum is not None:
                (int_range,) = descriptor.integer_range
                assert int_range.from_value <= spec.default <= int_range.to_value
        assert node.describe_parameter('mesh_topic').read_only
        assert not node.set_parameters([Parameter('mesh_topic', value='other')])[0].successful
    finally:
        node.destroy_node()


def test_params_file_is_loaded(context, repo_root, tmp_path):
    shipped = repo_root / 'config' / 'grasp_planner.yaml'
    node = GraspPlannerNode(context=context, cli_args=['--ros-args', '--params-file',
                                                       str(shipped)])
    node.destroy_node()
    custom = tmp_path / 'planner.yaml'
    custom.write_text(
        '/grasp_planner:\n  ros__parameters:\n    max_grasps: 3\n    gripper: franka_hand\n'
        '    gripper_overrides:\n      friction_coefficient: 0.9\n'
        '    decomposition:\n      fit_tolerance: 0.006\n')
    node = GraspPlannerNode(context=context, cli_args=['--ros-args', '--params-file',
                                                       str(custom)])
    try:
        settings = node.settings
        assert settings.plan_params.max_grasps == 3
        franka = load_gripper('franka_hand')
        assert settings.gripper.name == franka.name
        assert settings.gripper.max_opening == franka.max_opening
        assert settings.gripper.friction_coefficient == 0.9
        assert settings.decomposition.fit_tolerance == 0.006
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name, value, reason', [
    ('gripper', 'no_such_gripper', 'unknown gripper preset'),
    ('gripper_overrides.max_opening', 0.3, 'palm_width'),
    ('gripper_overrides.friction_coefficient', 7.0, 'out of range'),
    ('max_grasps', 0, 'out of range'),
    ('min_quality', math.nan, 'min_quality'),
    ('metric', 'l2', 'must be one of'),
    ('decomposition.plane_skip', 0.05, 'plane_skip'),
    ('default_timeout', 0.0, 'out of range'),
])
def test_bad_parameter_values_are_rejected(context, name, value, reason):
    node = GraspPlannerNode(context=context)
    try:
        before = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful
        assert reason in result.reason
        assert node.get_parameter(name).value == before
    finally:
        node.destroy_node()


def test_accepted_changes_reach_the_settings(context):
    node = GraspPlannerNode(context=context)
    try:
        results = node.set_parameters([
            Parameter('gripper', value='robotiq_2f140'),
            Parameter('gripper_overrides.pad_length', value=0.04),
            Parameter('metric', value='linf'),
            Parameter('cache_size', value=2),
        ])
        assert all(r.successful for r in results)
        settings = node.settings
        assert settings.gripper.name == 'robotiq_2f140' and settings.gripper.pad_length == 0.04
        assert settings.plan_params.metric == 'linf' and settings.cache_size == 2
    finally:
        node.destroy_node()


def test_end_effector_parameters_override_the_preset(context):
    from quadgrasp_core.end_effector import load_end_effector
    node = GraspPlannerNode(context=context, parameter_overrides=[
        Parameter('gripper', value='franka_hand'),
        Parameter('end_effector.parent_link', value='panda_link8'),
        Parameter('end_effector.tcp_to_parent',
                  value=[0.0, 0.0, 0.1034, 0.0, 0.0, -0.3826834, 0.9238795])])
    try:
        preset = load_end_effector('franka_hand')
        end_effector = node.settings.end_effector
        assert end_effector.parent_link == 'panda_link8'
        assert end_effector.finger_joints == preset.finger_joints
        assert end_effector.tcp_quaternion[2] == pytest.approx(-0.3826834)
        assert node.describe_parameter('moveit.action_name').read_only
        result = node.set_parameters([Parameter('end_effector.joint_map', value=[0.0, 1.0])])[0]
        assert not result.successful and 'joint_map' in result.reason
    finally:
        node.destroy_node()
