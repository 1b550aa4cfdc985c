"""
The ``grasp_planner`` node's parameter schema and its validated ``Settings`` (no ROS here).

``parameter_specs()`` lists every parameter once: name, default, description, range or
choices, read-only; ``msg_adapters.parameters`` turns a spec into a ``ParameterDescriptor``.
``settings_from_values`` validates a full set of values together (a gripper override that
makes the gripper inconsistent is rejected with the reason) into a ``Settings`` snapshot.
"""

import dataclasses
import math

from quadgrasp_core.decomposition import DecompositionParams
from quadgrasp_core.end_effector import load_end_effector
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.metrics import METRICS
from quadgrasp_core.grasping.params import CONTACT_DEPTHS, PlanParams
from quadgrasp_core.gripper import DEFAULT_GRIPPER, Gripper, GRIPPER_FIELDS, load_gripper
from quadgrasp_core.scene import support_plane_from_coefficients
from quadgrasp_core.serving.database import DatabaseError, GraspDatabase
from quadgrasp_core.vectors import unit_vector3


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

    Defaults of the planning thresholds are those of ``grasping.params.PlanParams`` and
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
    specs += _execution_specs(plan)
    specs += _decomposition_specs(DecompositionParams())
    specs += _end_effector_specs()
    specs += [
        ParameterSpec('mesh_topic', 'mesh', 'Topic of shape_msgs/Mesh objects (reliable; '
                      'latched or volatile publishers).', read_only=True),
        ParameterSpec('points_topic', 'points', 'Topic of sensor_msgs/PointCloud2 clouds of a '
                      'table scene (read best effort); a request with neither a mesh nor a '
                      'cloud plans on the newest of the last topic mesh and cloud.',
                      read_only=True),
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
        ParameterSpec('max_cloud_points', 5000000, 'Largest point cloud accepted, in points '
                      '(width x height); larger ones get RESULT_INVALID_CLOUD.', 1, 100000000),
        ParameterSpec('default_timeout', 10.0, 'Time budget of a request that sends a zero '
                      'timeout, seconds.', 0.001, 3600.0),
        ParameterSpec('cache_size', 8, 'Number of prepared objects (decompositions) kept in the '
                      'cache.', 1, 256),
        ParameterSpec('plan_cache_size', 64, 'Number of plans kept in the cache (in the '
                      "object's frame; a request that differs only in mesh_pose or header "
                      'reuses one).', 1, 4096),
        ParameterSpec('cache_megabytes', 512.0, 'Estimated memory (MB) the object, plan and '
                      'selection caches may hold together; the least recently used objects '
                      'are dropped beyond it (the newest is always kept).', 1.0, 1000000.0),
        ParameterSpec('grasp_database', '', 'Grasp database (SQLite file of quadgrasp batch, '
                      'docs/batch.md): a request whose mesh hash or object_id is stored with the '
                      "same gripper and settings is answered from it; '': none."),
    ]
    return specs


def _planner_threshold_specs(plan):
    """Return the parameter specs of the planner's thresholds and model choices."""
    return [
        ParameterSpec('max_curvature', float(plan.max_curvature),
                      'Surfaces curved more than this (1/m) at a contact are skipped.',
                      1.0e-3, 1.0e6),
        ParameterSpec('metric', str(plan.metric), "Ranking metric: l1 or linf (the paper's "
                      'epsilon), margin (times its weight the grasp holds at grip_force), '
                      'robust (fraction of perturbed samples that hold), robust_margin (lower '
                      'quartile of the margin over those samples), robust_log_margin (mean '
                      'clipped log margin over those samples), robust_squeeze_margin (the same '
                      "with each sample's margin at most its squeeze margin).",
                      choices=METRICS.names()),
        ParameterSpec('contact_model', str(plan.contact_model),
                      'Contact patch model: mesh (numeric, clipped to the pad) or analytic '
                      '(closed forms).', choices=('mesh', 'analytic')),
        ParameterSpec('e_n_model', str(plan.e_n_model),
                      'Torsional eccentricity e_n: stress (Winkler pressure, the paper) or '
                      'ciocarlie (8/15 sqrt(ab)).', choices=('stress', 'ciocarlie')),
        ParameterSpec('contact_depth', str(plan.contact_depth),
                      "Pad depth: fixed (the gripper's indentation_depth) or force (each pad "
                      'pressed only until it carries grip_force, min_grip_force with '
                      'auto_grip_force; at most indentation_depth).', choices=CONTACT_DEPTHS),
        ParameterSpec('friction_edges', int(plan.friction_edges),
                      'Edges of the linearised friction ellipsoid per contact.', 3, 32),
    ]


def _execution_specs(plan):
    """Return the parameter specs of grasp execution and of the object's weight."""
    return [
        ParameterSpec('support_plane', [0.0, 0.0, 0.0, 0.0],
                      "Plane the object stands on, a x + b y + c z + d = 0 in the request's "
                      "frame, (a, b, c) into free space, metres; all zero: none. A request's "
                      'own plane replaces it.'),
        ParameterSpec('approach_direction', [0.0, 0.0, 0.0],
                      "Preferred approach direction in the request's frame; zero: any."),
        ParameterSpec('max_approach_angle', float(plan.max_approach_angle),
                      'Largest angle between approach axis and approach_direction, rad.',
                      0.0, math.pi),
        ParameterSpec('standoff', 0.0, 'Distance the open gripper travels along its approach '
                      'axis to the grasp (the path checked), m; 0.0: the larger of 0.1 m and '
                      'the finger depth.', 0.0, 2.0),
        ParameterSpec('keep_twins', bool(plan.keep_twins), 'Return both grasps of a half-turn '
                      'pair (for an asymmetric hand); false: the better one only.'),
        ParameterSpec('surface_postures', bool(plan.surface_postures), 'Also lay a pad on '
                      'sampled points of every convex region (surface postures); false: the '
                      "quadric postures only (the paper's, with their extensions)."),
        ParameterSpec('min_separation', float(plan.min_separation), 'Non-maximum suppression: '
                      'no returned grasp within this distance (m) and min_separation_angle of '
                      'a better one; 0.0 disables it.', 0.0, 2.0),
        ParameterSpec('min_separation_angle', float(plan.min_separation_angle),
                      'Angle (rad) of the non-maximum suppression.', 0.0, math.pi),
        ParameterSpec('contact_pairs_first', bool(plan.contact_pairs_first), 'Rank the best '
                      'grasp of every contact pair before the grasps that close on the same '
                      'places by another approach; false: by quality only (predicted failures '
                      'last either way).'),
        ParameterSpec('gravity', [0.0, 0.0, -1.0], "Direction of gravity in the request's "
                      'frame when the request sends none and has no support plane.'),
        ParameterSpec('gravity_cone', float(plan.gravity_cone), 'Grasps must hold the weight '
                      'for every gravity direction within this angle (rad) of the nominal.',
                      0.0, 1.5),
        ParameterSpec('density', float(plan.density), 'Density (kg/m^3) that gives the mass of '
                      'an object whose request sends none.', 1.0, 1.0e5),
        ParameterSpec('auto_grip_force', bool(plan.auto_grip_force), 'Choose the grip force '
                      "per grasp (the response's recommended_grip_forces, at most the "
                      "gripper's max_grip_force) instead of checking every grasp at "
                      'grip_force; true rejects only grasps needing more than '
                      'max_grip_force / safety_factor.'),
        ParameterSpec('safety_factor', float(plan.safety_factor), 'Factor of safety on the '
                      'load: a returned grasp needs at most grip_force (max_grip_force in auto '
                      'mode) / safety_factor, and is recommended safety_factor times what it '
                      'needs; 1.0: grasps that hold the static weight at exactly grip_force.',
                      1.0, 10.0),
        ParameterSpec('robust_candidates', int(plan.robust_candidates), 'Leading candidates '
                      'whose robustness is estimated.', 0, 1000),
        ParameterSpec('robust_samples', int(plan.robust_samples), 'Perturbed samples per '
                      'candidate of the robustness.', 1, 10000),
        ParameterSpec('position_sigma', float(plan.position_sigma), 'Standard deviation of the '
                      'object position in the robustness samples, m.', 0.0, 0.1),
        ParameterSpec('angle_sigma', float(plan.angle_sigma), 'Standard deviation of the '
                      'object orientation in the robustness samples, rad.', 0.0, 1.5),
        ParameterSpec('friction_sigma', float(plan.friction_sigma), 'Relative standard '
                      'deviation of the friction coefficient in the robustness samples.',
                      0.0, 1.0),
    ]


def _end_effector_specs():
    """Return the specs of the MoveIt end effector (overrides of the preset) and interfaces."""
    return [
        ParameterSpec('end_effector.parent_link', '', 'Link whose pose moveit_msgs/Grasp '
                      "grasp_pose gives (the SRDF end effector's parent_link); '': the "
                      "preset's."),
        ParameterSpec('end_effector.tcp_to_parent', [0.0] * 7, 'Pose of the gripper frame '
                      '(TCP) in the parent link, [x, y, z, qx, qy, qz, qw] (m); all zero: '
                      "the preset's."),
        ParameterSpec('end_effector.finger_joints', '', 'Finger joint names, comma '
                      "separated; '': the preset's."),
        ParameterSpec('end_effector.joint_map', [0.0, 0.0], 'Per finger joint: offset and '
                      'scale of position = offset + scale * opening width (m or rad, per m), '
                      "[offset_1, scale_1, ...]; all zero: the preset's."),
        ParameterSpec('moveit.action_name', 'grasp_planning', 'Name of the '
                      'grasping_msgs/action/GraspPlanning action (when the interfaces are '
                      'installed).', read_only=True),
        ParameterSpec('moveit.service_name', 'plan_moveit_grasps', 'Name of the '
                      'moveit_msgs/srv/GraspPlanning service (when the interfaces are '
                      'installed).', read_only=True),
        ParameterSpec('moveit.cluster_viewpoint', [0.0, 0.0, 0.0], 'Sensor origin of the '
                      "point_cluster of a grasping_msgs goal object, metres, in the object's "
                      'header frame (0, 0, 0: a camera-frame cluster).'),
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
    support_plane: object
    approach_direction: object
    gravity: tuple
    max_mesh_faces: int
    default_timeout: float
    max_cloud_points: int
    cache_size: int
    plan_cache_size: int
    marker_frame: str
    publish_markers: bool
    marker_grasps: int
    end_effector: object = None  # end_effector.EndEffector of the gripper, with overrides
    grasp_database: str = ''  # path of a quadgrasp batch database ('': none)
    cache_megabytes: float = 512.0  # estimated MB the caches may hold together
    cluster_viewpoint: tuple = (0.0, 0.0, 0.0)  # sensor origin of goal point clusters, m

    @property
    def decomposition_key(self):
        """Return the part of a cache key that the decomposition parameters make."""
        return repr(self.decomposition)


def _floats(values, count, name):
    """Return a parameter's list of ``count`` finite floats, ParameterError otherwise."""
    try:
        items = [float(v) for v in values]
    except (TypeError, ValueError):
        raise ParameterError(f'parameter {name} must be {count} numbers, got {values!r}') \
            from None
    if len(items) != count or not all(math.isfinite(v) for v in items):
        raise ParameterError(f'parameter {name} must be {count} finite numbers, got {values!r}')
    return tuple(items)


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
        contact_depth=values['contact_depth'],
        friction_edges=values['friction_edges'],
        max_approach_angle=values['max_approach_angle'],
        standoff=values['standoff'] or None, keep_twins=values['keep_twins'],
        surface_postures=values['surface_postures'],
        min_separation=values['min_separation'],
        min_separation_angle=values['min_separation_angle'],
        contact_pairs_first=values['contact_pairs_first'],
        gravity_cone=values['gravity_cone'], density=values['density'],
        auto_grip_force=values['auto_grip_force'], safety_factor=values['safety_factor'],
        robust_candidates=values['robust_candidates'],
        robust_samples=values['robust_samples'], position_sigma=values['position_sigma'],
        angle_sigma=values['angle_sigma'], friction_sigma=values['friction_sigma'])
    support_plane = support_plane_from_coefficients(
        _floats(values['support_plane'], 4, 'support_plane'))
    approach = _floats(values['approach_direction'], 3, 'approach_direction')
    gravity = _floats(values['gravity'], 3, 'gravity')
    unit_vector3('parameter gravity', gravity)  # a direction (PlanParams normalises it)
    grasp_database = str(values.get('grasp_database', ''))
    if grasp_database:
        try:
            GraspDatabase(grasp_database, readonly=True).close()
        except DatabaseError as error:
            raise ParameterError(f'parameter grasp_database: {error}') from None
    end_effector = load_end_effector(values['gripper']).with_overrides(
        parent_link=values['end_effector.parent_link'],
        tcp_to_parent=values['end_effector.tcp_to_parent'],
        finger_joints=values['end_effector.finger_joints'].split(','),
        joint_map=values['end_effector.joint_map'])
    return Settings(
        gripper=gripper, plan_params=plan_params, decomposition=decomposition,
        support_plane=support_plane, approach_direction=approach if any(approach) else None,
        gravity=gravity,
        max_mesh_faces=values['max_mesh_faces'], default_timeout=values['default_timeout'],
        max_cloud_points=values['max_cloud_points'],
        cache_size=values['cache_size'], plan_cache_size=values['plan_cache_size'],
        marker_frame=values['marker_frame'], publish_markers=values['publish_markers'],
        marker_grasps=values['marker_grasps'], end_effector=end_effector,
        grasp_database=grasp_database, cache_megabytes=float(values['cache_megabytes']),
        cluster_viewpoint=tuple(_floats(values['moveit.cluster_viewpoint'], 3,
                                        'moveit.cluster_viewpoint')))
