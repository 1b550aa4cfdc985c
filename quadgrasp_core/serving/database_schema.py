"""
The layout of the grasp database (one SQLite file; documented in docs/batch.md).

``SCHEMA`` creates the tables (``meta``, ``objects``, ``sources``, ``plans``, ``grasps``,
``grasp_metrics``: one row per (grasp, registered metric, value), ``failures``);
``EXPORT_COLUMNS`` are the columns of the Parquet export. Version 2 added ``grasp_metrics``,
version 3 the grasps' ``recommended_grip_force``; ``serving.database`` migrates a version 1
or 2 file when it opens it for writing.
"""

#: Version of the database layout (``meta`` table, key ``schema_version``).
SCHEMA_VERSION = 3
#: ``meta.format`` of a quadgrasp grasp database.
DATABASE_FORMAT = 'quadgrasp-grasp-database'

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS objects (
    digest TEXT PRIMARY KEY,
    object_id TEXT NOT NULL,
    source TEXT NOT NULL,
    scale REAL NOT NULL,
    input_vertices INTEGER NOT NULL,
    input_faces INTEGER NOT NULL,
    vertices INTEGER,
    faces INTEGER,
    regions INTEGER,
    min_x REAL, min_y REAL, min_z REAL,
    max_x REAL, max_y REAL, max_z REAL,
    mesh_json TEXT NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now'))
);
CREATE INDEX IF NOT EXISTS objects_object_id ON objects (object_id);
CREATE TABLE IF NOT EXISTS sources (
    source TEXT NOT NULL,
    scale REAL NOT NULL,
    file_size INTEGER,
    file_mtime_ns INTEGER,
    digest TEXT NOT NULL REFERENCES objects (digest),
    PRIMARY KEY (source, scale)
);
CREATE TABLE IF NOT EXISTS plans (
    plan_id INTEGER PRIMARY KEY,
    digest TEXT NOT NULL REFERENCES objects (digest),
    object_id TEXT NOT NULL,
    gripper TEXT NOT NULL,
    gripper_hash TEXT NOT NULL,
    settings_hash TEXT NOT NULL,
    success INTEGER NOT NULL,
    message TEXT NOT NULL,
    n_grasps INTEGER NOT NULL,
    feasible INTEGER,
    time_decomposition REAL,
    time_planning REAL,
    time_total REAL,
    planner_version TEXT NOT NULL,
    settings_json TEXT NOT NULL,
    gripper_json TEXT NOT NULL,
    counts_json TEXT NOT NULL,
    timings_json TEXT NOT NULL,
    result_json TEXT NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now')),
    UNIQUE (digest, gripper, gripper_hash, settings_hash)
);
CREATE INDEX IF NOT EXISTS plans_digest ON plans (digest, gripper, settings_hash);
CREATE INDEX IF NOT EXISTS plans_object_id ON plans (object_id, gripper, settings_hash);
CREATE TABLE IF NOT EXISTS grasps (
    plan_id INTEGER NOT NULL REFERENCES plans (plan_id) ON DELETE CASCADE,
    rank INTEGER NOT NULL,
    quality REAL,
    epsilon REAL,
    opening_width REAL,
    surface_id INTEGER,
    surface_type TEXT,
    x REAL, y REAL, z REAL,
    qx REAL, qy REAL, qz REAL, qw REAL,
    min_grip_force REAL,
    weight_margin REAL,
    robustness REAL,
    recommended_grip_force REAL,
    rotation_json TEXT NOT NULL,
    grasp_json TEXT NOT NULL,
    PRIMARY KEY (plan_id, rank)
);
CREATE TABLE IF NOT EXISTS grasp_metrics (
    plan_id INTEGER NOT NULL,
    rank INTEGER NOT NULL,
    metric TEXT NOT NULL,
    value REAL,
    PRIMARY KEY (plan_id, rank, metric),
    FOREIGN KEY (plan_id, rank) REFERENCES grasps (plan_id, rank) ON DELETE CASCADE
);
CREATE TABLE IF NOT EXISTS failures (
    source TEXT NOT NULL,
    object_id TEXT NOT NULL,
    digest TEXT,
    gripper TEXT NOT NULL,
    gripper_hash TEXT NOT NULL,
    settings_hash TEXT NOT NULL,
    stage TEXT NOT NULL,
    error TEXT NOT NULL,
    planner_version TEXT NOT NULL,
    file_size INTEGER,
    file_mtime_ns INTEGER,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now')),
    PRIMARY KEY (source, gripper, gripper_hash, settings_hash)
);
"""


#: Columns of the Parquet export (``GraspDatabase.export_parquet``), one row per stored grasp:
#: (name, table it comes from, type). Positions in metres and the quaternion (x, y, z, w) in
#: the mesh frame (after ``--scale``), as in the ``grasps`` table.
EXPORT_COLUMNS = (
    ('object_id', 'plans', 'str'), ('digest', 'objects', 'str'),
    ('source', 'objects', 'str'), ('gripper', 'plans', 'str'),
    ('gripper_hash', 'plans', 'str'), ('settings_hash', 'plans', 'str'),
    ('planner_version', 'plans', 'str'), ('rank', 'grasps', 'int'),
    ('quality', 'grasps', 'float'), ('epsilon', 'grasps', 'float'),
    ('opening_width', 'grasps', 'float'), ('surface_id', 'grasps', 'int'),
    ('surface_type', 'grasps', 'str'),
    ('x', 'grasps', 'float'), ('y', 'grasps', 'float'), ('z', 'grasps', 'float'),
    ('qx', 'grasps', 'float'), ('qy', 'grasps', 'float'), ('qz', 'grasps', 'float'),
    ('qw', 'grasps', 'float'), ('min_grip_force', 'grasps', 'float'),
    ('weight_margin', 'grasps', 'float'), ('robustness', 'grasps', 'float'),
    ('recommended_grip_force', 'grasps', 'float'), ('grasp_json', 'grasps', 'str'))
