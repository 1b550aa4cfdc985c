"""
The ``grasp_planner`` node's parameter schema and its validated ``Settings`` (no ROS here).

``parameter_specs()`` lists every parameter once: name, default, description, range or
choices, read-only; ``msg_adapters.parameters`` turns a spec into a ``ParameterDescriptor``.
``settings_from_values`` validates a full set of values together (a gripper override that
makes the gripper inconsistent is rejected with the reason) into a ``Settings`` snapshot.
"""

import dataclasses

from quadgrasp_core.decomposition import DecompositionParams
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.results import PlanParams
from quadgrasp_core.gripper import DEFAULT_GRIPPER, Gripper, GRIPPER_FIELDS, load_gripper


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: name, default, description, range or choices."""

    name: str
    default: object
    description: str
    minimum: object = None
    maximum: object = None
    choices: tuple = ()
    read_only: bool = False


def parameter_specs():
    """
    Return the specification of every node parameter, in declaration order.

    Defaults of the planning thresholds are those of ``grasping.results.PlanParams`` and
    ``decomposition.DecompositionParams``; ``config/grasp_planner.yaml`` holds the same values
    (tests check both against the YAML).
    """
    plan = PlanParams()
    specs = [
        ParameterSpec('gripper', DEFAULT_GRIPPER,
                      'Gripper preset name (config/grippers/<name>.yaml) or a YAML file path.'),
    ]
    for field in GRIPPER_FIELDS:
        specs.append(ParameterSpec(
            f'gripper_overrides.{field.name}', 0.0,
            f"Override of the gripper preset's {field.name} ({field.unit}): "
            f'{field.description}; 0.0 keeps the preset value.', 0.0, field.upper))
    specs += [
        ParameterSpec('max_grasps', int(plan.max_grasps),
                      'Most grasps returned when a request asks for 0.', 1, 1000),
        ParameterSpec('min_quality', float(plan.min_quality),
                      'Smallest quality (epsilon, dimensionless) returned when a request sends '
                      '0.0.', 0.0, 10.0),
    ]
    specs += _planner_threshold_specs(plan)
    specs += _decomposition_specs(DecompositionParams())
    specs += [
        ParameterSpec('mesh_topic', 'mesh', 'Topic of shape_msgs/Mesh objects (reliable; '
                      'latched or volatile publishers).', read_only=True),
        ParameterSpec('markers_topic', 'clusters', 'Topic of the visualization_msgs/'
                      'MarkerArray of regions, fitted surfaces and grasps.', read_only=True),
        ParameterSpec('service_name', 'plan_grasps', 'Name of the PlanGrasps service.',
                      read_only=True),
        ParameterSpec('marker_frame', 'object', 'Frame of the markers of meshes received on '
                      "the mesh topic (a request's markers use its header.frame_id)."),
        ParameterSpec('publish_markers', True, 'Publish markers after each decomposition '
                      'and plan.'),
        ParameterSpec('marker_grasps', 5, 'Number of top grasps drawn as gripper outlines.',
                      0, 100),
        ParameterSpec('max_mesh_faces', 200000, 'Largest mesh accepted, in triangles; larger '
                      'ones get RESULT_MESH_TOO_LARGE.', 1, 10000000),
        ParameterSpec('default_timeout', 10.0, 'Time budget of a request that sends a zero '
                      'timeout, seconds.', 0.001, 3600.0),
        ParameterSpec('cache_size', 8, 'Number of prepared objects (decompositions) kept in the '
                      'cache.', 1, 256),
        ParameterSpec('plan_cache_size', 64, 'Number of plans kept in the cache (in the '
                      "object's frame; a request that differs only in mesh_pose or header "
                      'reuses one).', 1, 4096),
    ]
    return specs


def _planner_threshold_specs(plan):
    """Return the parameter specs of the planner's thresholds and model choices."""
    return [
        ParameterSpec('max_curvature', float(plan.max_curvature),
                      'Surfaces curved more than this (1/m) at a contact are skipped.',
                      1.0e-3, 1.0e6),
        ParameterSpec('metric', str(plan.metric), 'Quality metric used for ranking.',
                      choices=('l1', 'linf')),
        ParameterSpec('contact_model', str(plan.contact_model),
                      'Contact patch model: mesh (numeric, clipped to the pad) or analytic '
                      '(closed forms).', choices=('mesh', 'analytic')),
        ParameterSpec('e_n_model', str(plan.e_n_model),
                      'Torsional eccentricity e_n: stress (Winkler pressure, the paper) or '
                      'ciocarlie (8/15 sqrt(ab)).', choices=('stress', 'ciocarlie')),
        ParameterSpec('friction_edges', int(plan.friction_edges),
                      'Edges of the linearised friction ellipsoid per contact.', 3, 32),
    ]


def _decomposition_specs(params):
    """Return the parameter specs of the decomposition thresholds (decomposition.<field>)."""
    return [
        ParameterSpec('decomposition.fit_tolerance', float(params.fit_tolerance),
                      'Merging stops when the least merge cost (RMS distance to the fitted '
                      'quadric, relative to the bounding-box diagonal) exceeds this.', 1e-9, 0.1),
        ParameterSpec('decomposition.plane_tolerance', float(params.plane_tolerance),
                      'A region whose RMS distance to its best plane (relative to the '
                      'diagonal) is at most this is a plane.', 1e-9, 0.1),
        ParameterSpec('decomposition.hierarchy_factor', float(params.hierarchy_factor),
                      'The merge hierarchy is built up to fit_tolerance times this.',
                      1.0, 100.0),
        ParameterSpec('decomposition.plane_skip', float(params.plane_skip),
                      'Speed shortcut: unions closer than this to a plane are costed as planes '
                      '(0 disables it; at most plane_tolerance).', 0.0, 0.1),
    ]


@dataclasses.dataclass(frozen=True)
class Settings:
    """A consistent snapshot of the node's parameters, built and validated together."""

    gripper: Gripper
    plan_params: PlanParams
    decomposition: DecompositionParams
    max_mesh_faces: int
    default_timeout: float
    cache_size: int
    plan_cache_size: int
    marker_frame: str
    publish_markers: bool
    marker_grasps: int

    @property
    def decomposition_key(self):
        """Return the part of a cache key that the decomposition parameters make."""
        return repr(self.decomposition)


def settings_from_values(values):
    """
    Return validated Settings from a mapping of parameter names to values.

    Raises ``GripperError`` or ``ParameterError`` (with a message naming the parameter) when a
    value or a combination is invalid.
    """
    for spec in parameter_specs():
        if spec.choices and values[spec.name] not in spec.choices:
            raise ParameterError(
                f'parameter {spec.name} = {values[spec.name]!r} must be one of {spec.choices}')
    gripper = load_gripper(values['gripper'])
    overrides = {field.name: values[f'gripper_overrides.{field.name}']
                 for field in GRIPPER_FIELDS}
    gripper = gripper.with_overrides(**overrides)
    decomposition = DecompositionParams(**{
        name[len('decomposition.'):]: value for name, value in values.items()
        if name.startswith('decomposition.')})
    plan_params = PlanParams(
        max_grasps=values['max_grasps'], min_quality=values['min_quality'],
        max_curvature=values['max_curvature'], metric=values['metric'],
        contact_model=values['contact_model'], e_n_model=values['e_n_model'],
        friction_edges=values['friction_edges'])
    return Settings(
        gripper=gripper, plan_params=plan_params, decomposition=decomposition,
        max_mesh_faces=values['max_mesh_faces'], default_timeout=values['default_timeout'],
        cache_size=values['cache_size'], plan_cache_size=values['plan_cache_size'],
        marker_frame=values['marker_frame'], publish_markers=values['publish_markers'],
        marker_grasps=values['marker_grasps'])
