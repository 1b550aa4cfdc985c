# Parameters of the grasp_planner node with their defaults (the node declares the same
# defaults; test_node_parameters.py checks both against this file).
# Use: grasp_planner --ros-args --params-file config/grasp_planner.yaml
# Units SI: metres, seconds, 1/m for curvature; qualities are dimensionless epsilons.
/grasp_planner:
  ros__parameters:
    # Gripper preset name (config/grippers/<name>.yaml) or a YAML file path.
    gripper: robotiq_2f85
    # Overrides of the preset's values; 0.0 keeps the preset value.
    gripper_overrides:
      min_opening: 0.0  # m, [0, 2]
      max_opening: 0.0  # m, [0, 2]
      pad_width: 0.0  # m, [0, 2]
      pad_length: 0.0  # m, [0, 2]
      finger_depth: 0.0  # m, [0, 2]
      finger_thickness: 0.0  # m, [0, 2]
      finger_width: 0.0  # m, [0, 2]
      palm_width: 0.0  # m, [0, 2]
      palm_depth: 0.0  # m, [0, 2]
      palm_thickness: 0.0  # m, [0, 2]
      friction_coefficient: 0.0  # dimensionless, [0, 5]
      indentation_depth: 0.0  # m, [0, 2]
      pad_stiffness: 0.0  # Pa/m, [0, 1e+13]
      min_grip_force: 0.0  # N, [0, 100000]
      max_grip_force: 0.0  # N, [0, 100000]
      grip_force: 0.0  # N, [0, 100000]
      pregrasp_clearance: 0.0  # m, [0, 2]
      support_clearance: 0.0  # m, [0, 2]
    # Most grasps returned when a request asks for 0. Range [1, 1000].
    max_grasps: 10
    # Smallest quality (epsilon, dimensionless) returned when a request sends 0.0. Range [0, 10].
    min_quality: 0.0
    # Surfaces curved more than this (1/m) at a contact are skipped. Range [0.001, 1e+06].
    max_curvature: 200.0
    # Ranking metric: l1 or linf (the paper's epsilon), margin (times its weight the grasp holds
    # at grip_force), robust (fraction of perturbed samples that hold), robust_margin (lower
    # quartile of the margin over those samples), robust_log_margin (mean clipped log margin
    # over those samples), robust_squeeze_margin (the same with each sample's margin at most its
    # squeeze margin). One of: l1, linf, margin, robust, robust_margin, robust_log_margin,
    # robust_squeeze_margin.
    metric: robust_squeeze_margin
    # Contact patch model: mesh (numeric, clipped to the pad) or analytic (closed forms). One of:
    # mesh, analytic.
    contact_model: mesh
    # Torsional eccentricity e_n: stress (Winkler pressure, the paper) or ciocarlie (8/15
    # sqrt(ab)). One of: stress, ciocarlie.
    e_n_model: stress
    # Pad depth: fixed (the gripper's indentation_depth) or force (each pad pressed only until
    # it carries grip_force, min_grip_force with auto_grip_force; at most indentation_depth).
    # One of: fixed, force.
    contact_depth: fixed
    # Edges of the linearised friction ellipsoid per contact. Range [3, 32].
    friction_edges: 8
    # Plane the object stands on, a x + b y + c z + d = 0 in the request's frame, (a, b, c)
    # into free space, metres; all zero: none. A request's own plane replaces it.
    support_plane: [0.0, 0.0, 0.0, 0.0]
    # Preferred approach direction in the request's frame; zero: any.
    approach_direction: [0.0, 0.0, 0.0]
    # Largest angle between approach axis and approach_direction, rad. Range [0, 3.14159].
    max_approach_angle: 3.141592653589793
    # Distance the open gripper travels along its approach axis to the grasp (the path
    # checked), m; 0.0: the larger of 0.1 m and the finger depth. Range [0, 2].
    standoff: 0.0
    # Return both grasps of a half-turn pair (for an asymmetric hand); false: the better one
    # only.
    keep_twins: false
    # Also lay a pad on sampled points of every convex region (surface postures); false: the
    # quadric postures only (the paper's, with their extensions).
    surface_postures: true
    # Non-maximum suppression: no returned grasp within this distance (m) and
    # min_separation_angle of a better one; 0.0 disables it. Range [0, 2].
    min_separation: 0.01
    # Angle (rad) of the non-maximum suppression. Range [0, 3.14159].
    min_separation_angle: 0.2617993877991494
    # Rank the best grasp of every contact pair before the grasps that close on the same places
    # by another approach; false: by quality only (predicted failures last either way).
    contact_pairs_first: true
    # Direction of gravity in the request's frame when the request sends none and has no
    # support plane.
    gravity: [0.0, 0.0, -1.0]
    # Grasps must hold the weight for every gravity direction within this angle (rad) of the
    # nominal. Range [0, 1.5].
    gravity_cone: 0.17453292519943295
    # Density (kg/m^3) that gives the mass of an object whose request sends none. Range [1,
    # 100000].
    density: 500.0
    # Choose the grip force per grasp (the response's recommended_grip_forces, at most the
    # gripper's max_grip_force) instead of checking every grasp at grip_force; true rejects only
    # grasps needing more than max_grip_force / safety_factor.
    auto_grip_force: false
    # Factor of safety on the load: a returned grasp needs at most grip_force (max_grip_force in
    # auto mode) / safety_factor, and is recommended safety_factor times what it needs; 1.0:
    # grasps that hold the static weight at exactly grip_force. Range [1, 10].
    safety_factor: 1.5
    # Leading candidates whose robustness is estimated. Range [0, 1000].
    robust_candidates: 10
    # Perturbed samples per candidate of the robustness. Range [1, 10000].
    robust_samples: 16
    # Standard deviation of the object position in the robustness samples, m. Range [0, 0.1].
    position_sigma: 0.002
    # Standard deviation of the object orientation in the robustness samples, rad. Range [0,
    # 1.5].
    angle_sigma: 0.03490658503988659
    # Relative standard deviation of the friction coefficient in the robustness samples. Range
    # [0, 1].
    friction_sigma: 0.1
    # Decomposition thresholds, relative to the bounding-box diagonal.
    decomposition:
      # Merging stops when the least merge cost (RMS distance to the fitted quadric, relative to
      # the bounding-box diagonal) exceeds this. Range [1e-09, 0.1].
      fit_tolerance: 0.004
      # A region whose RMS distance to its best plane (relative to the diagonal) is at most this
      # is a plane. Range [1e-09, 0.1].
      plane_tolerance: 0.002
      # The merge hierarchy is built up to fit_tolerance times this. Range [1, 100].
      hierarchy_factor: 4.0
      # Speed shortcut: unions closer than this to a plane are costed as planes (0 disables it; at
      # most plane_tolerance). Range [0, 0.1].
      plane_skip: 0.0
    # MoveIt end effector (moveit_msgs/Grasp): overrides of the preset's end_effector mapping
    # (config/grippers/<name>.yaml; docs/moveit.md).
    end_effector:
      # Link whose pose grasp_pose gives (the SRDF end effector's parent_link); '': the preset's.
      parent_link: ''
      # Pose of the gripper frame (TCP) in the parent link, [x, y, z, qx, qy, qz, qw] (m); all
      # zero: the preset's.
      tcp_to_parent: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      # Finger joint names, comma separated; '': the preset's.
      finger_joints: ''
      # Per finger joint: offset and scale of position = offset + scale * opening width,
      # [offset_1, scale_1, ...]; all zero: the preset's.
      joint_map: [0.0, 0.0]
    # MoveIt interfaces, offered when moveit_msgs and grasping_msgs are installed (read-only).
    moveit:
      # Name of the grasping_msgs/action/GraspPlanning action.
      action_name: grasp_planning
      # Name of the moveit_msgs/srv/GraspPlanning service.
      service_name: plan_moveit_grasps
      # Sensor origin of the point_cluster of a grasping_msgs goal object, metres, in the
      # object's header frame (0, 0, 0: a camera-frame cluster).
      cluster_viewpoint: [0.0, 0.0, 0.0]
    # Topic of shape_msgs/Mesh objects: reliable, latched (transient local) or volatile publishers.
    # Read-only (set at start).
    mesh_topic: mesh
    # Topic of sensor_msgs/PointCloud2 clouds of a table scene (read best effort); a request
    # with neither a mesh nor a cloud plans on the newest of the last topic mesh and cloud.
    # Read-only (set at start).
    points_topic: points
    # Topic of the visualization_msgs/MarkerArray of regions, fitted surfaces and grasps.
    # Read-only (set at start).
    markers_topic: clusters
    # Name of the PlanGrasps service. Read-only (set at start).
    service_name: plan_grasps
    # Frame of the markers of meshes received on the mesh topic (a request's markers use its
    # header.frame_id).
    marker_frame: object
    # Publish markers after each decomposition and plan.
    publish_markers: true
    # Number of top grasps drawn as gripper outlines. Range [0, 100].
    marker_grasps: 5
    # Largest mesh accepted, in triangles; larger ones get RESULT_MESH_TOO_LARGE. Range [1,
    # 1e+07].
    max_mesh_faces: 200000
    # Largest point cloud accepted, in points (width x height); larger ones get
    # RESULT_INVALID_CLOUD. Range [1, 1e+08].
    max_cloud_points: 5000000
    # Time budget of a request that sends a zero timeout, seconds. Range [0.001, 3600].
    default_timeout: 10.0
    # Number of prepared objects (decompositions) kept in the cache. Range [1, 256].
    cache_size: 8
    # Number of plans kept in the cache (in the object's frame; a request that differs only in
    # mesh_pose or header reuses one). Range [1, 4096].
    plan_cache_size: 64
    # Estimated memory (MB) the object, plan and selection caches may hold together; the least
    # recently used objects are dropped beyond it (the newest is always kept). Range [1, 1e+06].
    cache_megabytes: 512.0
    # Grasp database (SQLite file of quadgrasp batch, docs/batch.md): a request whose mesh hash
    # or object_id is stored with the same gripper and settings is answered from it; '': none.
    grasp_database: ''
