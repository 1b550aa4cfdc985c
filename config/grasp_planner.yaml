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
      max_grip_force: 0.0  # N, [0, 100000]
    # Most grasps returned when a request asks for 0. Range [1, 1000].
    max_grasps: 10
    # Smallest quality (epsilon, dimensionless) returned when a request sends 0.0. Range [0, 10].
    min_quality: 0.0
    # Surfaces curved more than this (1/m) at a contact are skipped. Range [0.001, 1e+06].
    max_curvature: 200.0
    # Quality metric used for ranking. One of: l1, linf.
    metric: l1
    # Contact patch model: mesh (numeric, clipped to the pad) or analytic (closed forms). One of:
    # mesh, analytic.
    contact_model: mesh
    # Torsional eccentricity e_n: stress (Winkler pressure, the paper) or ciocarlie (8/15
    # sqrt(ab)). One of: stress, ciocarlie.
    e_n_model: stress
    # Edges of the linearised friction ellipsoid per contact. Range [3, 32].
    friction_edges: 8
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
    # Topic of shape_msgs/Mesh objects: reliable, latched (transient local) or volatile publishers.
    # Read-only (set at start).
    mesh_topic: mesh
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
    # Time budget of a request that sends a zero timeout, seconds. Range [0.001, 3600].
    default_timeout: 10.0
    # Number of prepared objects (decompositions) kept in the cache. Range [1, 256].
    cache_size: 8
    # Number of plans kept in the cache (in the object's frame; a request that differs only in
    # mesh_pose or header reuses one). Range [1, 4096].
    plan_cache_size: 64
