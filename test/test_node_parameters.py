"""Tests of the grasp_planner node's parameters: declarations, the YAML file, validation."""

import math

import pytest
from quadgrasp_core import planner as core_planner
from quadgrasp_core.decomposition import DecompositionParams
from quadgrasp_core.gripper import DEFAULT_GRIPPER
from quadgrasp_core.gripper import load_gripper
from quadgrasp_ros.grasp_planner import GraspPlannerNode
from quadgrasp_ros.grasp_planner import parameter_specs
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


def test_defaults_follow_the_core_defaults():
    specs = {spec.name: spec.default for spec in parameter_specs()}
    plan = core_planner.PlanParams()
    decomposition = DecompositionParams()
    assert specs['gripper'] == DEFAULT_GRIPPER
    for name in ('max_grasps', 'min_quality', 'max_curvature', 'metric', 'contact_model',
                 'e_n_model', 'friction_edges'):
        assert specs[name] == getattr(plan, name), name
    for name in ('fit_tolerance', 'plane_tolerance', 'hierarchy_factor', 'plane_skip'):
        assert specs[f'decomposition.{name}'] == getattr(decomposition, name), name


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
        assert settings.plan_params.decomposition.fit_tolerance == 0.006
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
