"""
The grasp database of ``quadgrasp batch``: schema, writing and reading (one SQLite file).

No ROS here. The schema is documented in ``docs/batch.md``; in short:

- ``objects``: one row per mesh content (``digest``: ``decomposition.meshes.mesh_digest`` of
  the scaled arrays), with its name (``object_id``), source, counts, bounds and the plan JSON's
  ``mesh`` object; ``sources``: every file (path, scale, size, mtime) seen with its digest, so
  a rerun skips unchanged files without reading them;
- ``plans``: one row per (object digest, gripper name, gripper hash, settings hash) with the
  counts, timings, planner version, settings JSON and the plan JSON's result entry (without
  its grasps);
- ``grasps``: one row per ranked grasp of a plan: the scalar columns a query needs plus the
  whole plan JSON grasp (``quadgrasp_ros.cli_json.grasp_json``) and the exact rotation;
- ``failures``: a mesh (or a mesh and gripper) that could not be planned, with its error.

A plan's key is ``plan_key(params, gripper, decomposition)``: the gripper's name, the hash of
the gripper's fields (``gripper_hash``) and the hash of the planner and decomposition settings
(``settings_hash``), computed from their values after the defaults the planner applies
(gravity None is -z, or against the support plane's normal), so the node's parameters and the
batch's command line give the same hash for the same plan.

``GraspDatabase(path).lookup(digest_or_object_id, gripper, settings_hash)`` returns a
``StoredPlan`` (the attributes of a ``grasping.results.PlanResult`` that the response and the
markers read, grasps in the mesh frame) or None; ``serve_from_database`` fills a
``serving.requests.PlanOutcome`` from it (the node's hook).
"""

import dataclasses
import hashlib
import json
import math
import sqlite3
import threading

import numpy as np
from quadgrasp_core.grasping.rejections import success_message

#: Version of the database layout (``meta`` table, key ``schema_version``).
SCHEMA_VERSION = 1
#: ``meta.format`` of a quadgrasp grasp database.
DATABASE_FORMAT = 'quadgrasp-grasp-database'
# Significant digits of the floats in the settings hash: far below any physical effect, above
# the round-off of bringing a request's context into the mesh frame (CONTEXT_DIGITS = 12).
SETTINGS_DIGITS = 12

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
    rotation_json TEXT NOT NULL,
    grasp_json TEXT NOT NULL,
    PRIMARY KEY (plan_id, rank)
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
    ('grasp_json', 'grasps', 'str'))


class DatabaseError(Exception):
    """A file that is not a grasp database of this version, or a bad record."""


# ---- the key of a plan ----

def _canonical(value):
    """Return a JSON value of a setting: floats to SETTINGS_DIGITS digits, sets sorted."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if not math.isfinite(value):
            return str(value)
        return float(f'{value:.{SETTINGS_DIGITS}g}') + 0.0
    if isinstance(value, (frozenset, set)):
        return sorted(_canonical(v) for v in value)
    if hasattr(value, 'normal') and hasattr(value, 'offset'):  # a SupportPlane
        return {'normal': _canonical(tuple(value.normal)), 'offset': _canonical(value.offset)}
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [_canonical(v) for v in value.tolist()]
    if isinstance(value, (tuple, list)):
        return [_canonical(v) for v in value]
    if dataclasses.is_dataclass(value):
        return {f.name: _canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}
    raise DatabaseError(f'setting of type {type(value).__name__} has no canonical form')


def settings_dict(params, decomposition=None):
    """
    Return the canonical settings of a plan: every PlanParams and DecompositionParams field.

    Parameters
    ----------
    params : grasping.results.PlanParams
        In the mesh frame. ``gravity`` None is replaced by what the planner uses (against the
        support plane's normal, else -z), so both spellings give the same settings.
    decomposition : decomposition.DecompositionParams, optional
        None: the defaults (what ``GraspableObject.from_mesh`` uses without parameters).

    """
    from quadgrasp_core.decomposition import DecompositionParams
    plan = {f.name: _canonical(getattr(params, f.name)) for f in dataclasses.fields(params)
            if f.name != 'obstacles'}
    if params.obstacles:  # by content; absent when none (the hashes of stored plans stay)
        plan['obstacles'] = [obstacle.digest for obstacle in params.obstacles]
    if params.gravity is None:
        gravity = ((0.0, 0.0, -1.0) if params.support_plane is None
                   else tuple(-float(v) for v in params.support_plane.normal))
        plan['gravity'] = _canonical(gravity)
    return {'plan': plan,
            'decomposition': _canonical(decomposition or DecompositionParams())}


def _digest(document):
    """Return the 32-hex-digit BLAKE2b of a JSON document (sorted keys, no spaces)."""
    text = json.dumps(document, sort_keys=True, separators=(',', ':'), allow_nan=False)
    return hashlib.blake2b(text.encode('utf-8'), digest_size=16).hexdigest()


def settings_hash(params, decomposition=None):
    """Return the hash of ``settings_dict(params, decomposition)`` (32 hex digits)."""
    return _digest(settings_dict(params, decomposition))


def gripper_hash(gripper):
    """Return the hash of every field of a ``gripper.Gripper`` (32 hex digits)."""
    return _digest(_canonical(gripper.to_dict()))


def plan_key(params, gripper, decomposition=None):
    """Return ``(gripper name, gripper hash, settings hash)``: the key of a plan of an object."""
    return gripper.name, gripper_hash(gripper), settings_hash(params, decomposition)


# ---- what a lookup returns ----

def _number(value, missing=math.nan):
    """Return a float of a JSON number (``missing`` for null)."""
    return missing if value is None else float(value)


@dataclasses.dataclass(frozen=True)
class StoredContact:
    """One pad's contact of a stored grasp (the fields of ``contact.patches.ContactPatch``)."""

    area: float
    e_n: float
    e_n_ciocarlie: float
    normal_force: float
    max_pressure: float
    centroid: np.ndarray
    normal: np.ndarray
    method: str


@dataclasses.dataclass(frozen=True)
class StoredGrasp:
    """A grasp read from the database, in the mesh frame (the attributes of ``Grasp``)."""

    rank: int
    position: np.ndarray
    rotation: np.ndarray
    quaternion_xyzw: np.ndarray
    quality: float
    quality_l1: float
    quality_linf: float
    epsilon: float
    ranking_metric: str
    opening_width: float
    surface_id: int
    surface_type: int
    contacts: tuple
    pregrasp_distance: float
    approach_angle: float
    support_clearance: float
    min_grip_force: float
    weight_margin: float
    robustness: float
    document: dict

    @classmethod
    def from_json(cls, document, rotation):
        """Return the grasp of its plan JSON object and its (3, 3) rotation."""
        from quadgrasp_core.decomposition.surfaces import SurfaceType
        contacts = tuple(StoredContact(
            area=_number(c['area']), e_n=_number(c['e_n']),
            e_n_ciocarlie=_number(c['e_n_ciocarlie']),
            normal_force=_number(c['normal_force']), max_pressure=_number(c['max_pressure']),
            centroid=np.array([_number(v) for v in c['centroid']]),
            normal=np.array([_number(v) for v in c['normal']]), method=c['method'])
            for c in document['contacts'])
        return cls(
            rank=int(document['rank']),
            position=np.array(document['position'], dtype=np.float64),
            rotation=np.array(rotation, dtype=np.float64).reshape(3, 3),
            quaternion_xyzw=np.array(document['quaternion_xyzw'], dtype=np.float64),
            quality=_number(document['quality']), quality_l1=_number(document['quality_l1']),
            quality_linf=_number(document['quality_linf']),
            epsilon=_number(document['epsilon']), ranking_metric=document['ranking_metric'],
            opening_width=_number(document['opening_width']),
            surface_id=int(document['surface_id']),
            surface_type=SurfaceType(int(document['surface_type_id'])),
            contacts=contacts, pregrasp_distance=_number(document['pregrasp_distance']),
            approach_angle=_number(document['approach_angle']),
            support_clearance=_number(document['support_clearance'], math.inf),
            min_grip_force=_number(document['min_grip_force']),
            weight_margin=_number(document['weight_margin']),
            robustness=_number(document['robustness']), document=document)


@dataclasses.dataclass
class StoredPlan:
    """
    A plan read from the database: what the node's response and markers read of a PlanResult.

    ``grasps`` are in the mesh frame, best first. ``graspable`` and ``graspable_regions`` are
    None and empty (the database holds no decomposition): a caller that has the prepared
    object (a cached one) may set them for the markers.
    """

    plan_id: int
    digest: str
    object_id: str
    gripper: str
    settings_hash: str
    success: bool
    message: str
    grasps: list
    counts: dict
    timings: dict
    mass: float
    center_of_mass: np.ndarray
    gravity: np.ndarray
    torque_scale: float
    warning: str
    planner_version: str
    result_document: dict
    n_faces: int = 0
    graspable: object = None
    graspable_regions: list = dataclasses.field(default_factory=list)
    candidates: list = dataclasses.field(default_factory=list)


# ---- the database ----

class GraspDatabase:
    """
    A grasp database file (created with the schema when missing; see the module docstring).

    One connection per instance, usable from several threads (a lock serialises it). The
    writer (``quadgrasp batch``) commits one transaction per record, so a reader or an
    interrupted run always sees whole records.
    """

    def __init__(self, path, readonly=False):
        self.path = str(path)
        self._lock = threading.Lock()
        try:
            if readonly:
                uri = 'file:' + self.path + '?mode=ro'
                self._db = sqlite3.connect(uri, uri=True, check_same_thread=False)
            else:
                self._db = sqlite3.connect(self.path, check_same_thread=False)
                self._db.execute('PRAGMA journal_mode = WAL')
                self._db.executescript(SCHEMA)
                with self._db:
                    self._db.execute('INSERT OR IGNORE INTO meta VALUES (?, ?)',
                                     ('format', DATABASE_FORMAT))
                    self._db.execute('INSERT OR IGNORE INTO meta VALUES (?, ?)',
                                     ('schema_version', str(SCHEMA_VERSION)))
            meta = dict(self._db.execute('SELECT key, value FROM meta'))
        except sqlite3.DatabaseError as error:
            raise DatabaseError(f'{self.path} is not a grasp database: {error}') from error
        if meta.get('format') != DATABASE_FORMAT or \
                meta.get('schema_version') != str(SCHEMA_VERSION):
            raise DatabaseError(f'{self.path} is not a grasp database of schema version '
                                f'{SCHEMA_VERSION} (meta: {meta})')
        self._db.execute('PRAGMA foreign_keys = ON')

    def close(self):
        """Close the connection."""
        with self._lock:
            self._db.close()

    def __enter__(self):
        """Return the database."""
        return self

    def __exit__(self, *exc):
        """Close the database."""
        self.close()

    # ---- reading ----

    def query(self, sql, parameters=()):
        """Return all rows of a read query."""
        with self._lock:
            return self._db.execute(sql, parameters).fetchall()

    def has_plan(self, digest, gripper_name, gripper_digest, settings_digest):
        """Return whether a plan of this object, gripper and settings is stored."""
        rows = self.query('SELECT 1 FROM plans WHERE digest = ? AND gripper = ? AND '
                          'gripper_hash = ? AND settings_hash = ?',
                          (digest, gripper_name, gripper_digest, settings_digest))
        return bool(rows)

    def known_file(self, source, scale, size, mtime_ns):
        """Return ``(digest, min_z)`` of a file stored unchanged (same size and mtime), or None."""
        if size is None:
            return None
        rows = self.query('SELECT s.digest, o.min_z FROM sources AS s JOIN objects AS o ON '
                          'o.digest = s.digest WHERE s.source = ? AND s.scale = ? AND '
                          's.file_size = ? AND s.file_mtime_ns = ?',
                          (source, float(scale), int(size), int(mtime_ns)))
        return tuple(rows[0]) if rows else None

    def has_failure(self, source, gripper_name, gripper_digest, settings_digest, size,
                    mtime_ns):
        """Return whether this file (unchanged) is recorded as failed with this gripper."""
        rows = self.query('SELECT file_size, file_mtime_ns FROM failures WHERE source = ? AND '
                          'gripper = ? AND gripper_hash = ? AND settings_hash = ?',
                          (source, gripper_name, gripper_digest, settings_digest))
        return bool(rows) and size is not None and tuple(rows[0]) == (size, mtime_ns)

    def lookup(self, digest_or_object_id, gripper, settings_digest):
        """
        Return the stored plan of an object, gripper and settings, or None.

        Parameters
        ----------
        digest_or_object_id : str
            The mesh's content hash (``mesh_digest``) or its ``object_id`` (name); a digest
            is tried first.
        gripper : gripper.Gripper or str
            A Gripper matches its name and the hash of its fields; a name matches the name
            only (the newest such plan).
        settings_digest : str
            ``settings_hash(params, decomposition)``.

        """
        if isinstance(gripper, str):
            condition, values = 'gripper = ?', (gripper,)
        else:
            condition, values = 'gripper = ? AND gripper_hash = ?', (
                gripper.name, gripper_hash(gripper))
        columns = ('plan_id, digest, object_id, gripper, settings_hash, success, message, '
                   'planner_version, result_json')
        row = None
        for column in ('digest', 'object_id'):
            rows = self.query(
                f'SELECT {columns} FROM plans WHERE {column} = ? AND {condition} AND '
                f'settings_hash = ? ORDER BY plan_id DESC LIMIT 1',
                (digest_or_object_id,) + values + (settings_digest,))
            if rows:
                row = rows[0]
                break
        if row is None:
            return None
        plan_id, digest, object_id, name, settings, success, message, version, text = row
        result = json.loads(text)
        grasps = [StoredGrasp.from_json(json.loads(document), json.loads(rotation))
                  for document, rotation in self.query(
                      'SELECT grasp_json, rotation_json FROM grasps WHERE plan_id = ? '
                      'ORDER BY rank', (plan_id,))]
        result['grasps'] = [g.document for g in grasps]
        return StoredPlan(
            plan_id=plan_id, digest=digest, object_id=object_id, gripper=name,
            settings_hash=settings, success=bool(success), message=message, grasps=grasps,
            counts=dict(result['counts']),
            timings={k: _number(v) for k, v in result['timings'].items()},
            mass=_number(result['mass']),
            center_of_mass=np.array([_number(v) for v in result['center_of_mass']]),
            gravity=np.array([_number(v) for v in result['gravity']]),
            torque_scale=_number(result['torque_scale']), warning=result['warning'],
            planner_version=version, result_document=result,
            n_faces=int(result['mesh'].get('faces', result['mesh']['input_faces'])))

    def plan_document(self, digest_or_object_id, gripper, settings_digest):
        """Return the ``quadgrasp plan --json`` document of one stored plan, or None."""
        plan = self.lookup(digest_or_object_id, gripper, settings_digest)
        if plan is None:
            return None
        (settings_text, gripper_text), = self.query(
            'SELECT settings_json, gripper_json FROM plans WHERE plan_id = ?', (plan.plan_id,))
        settings = json.loads(settings_text)
        return {'format': 'quadgrasp-plan', 'version': 1, 'gripper': json.loads(gripper_text),
                'params': settings.get('options', {}), 'results': [plan.result_document]}

    def grasp_rows(self):
        """
        Return every stored grasp joined with its object, gripper and settings.

        One dict per grasp (keys: the names of ``EXPORT_COLUMNS``), ordered by object,
        gripper, settings and rank; ``grasp_json`` is the plan JSON grasp as stored (a
        string).
        """
        columns = ', '.join(f'{table}.{name}' for name, table, _ in EXPORT_COLUMNS)
        rows = self.query(
            f'SELECT {columns} FROM grasps JOIN plans ON plans.plan_id = grasps.plan_id '
            'JOIN objects ON objects.digest = plans.digest ORDER BY plans.object_id, '
            'plans.digest, plans.gripper, plans.gripper_hash, plans.settings_hash, grasps.rank')
        return [dict(zip((name for name, _, _ in EXPORT_COLUMNS), row)) for row in rows]

    def export_parquet(self, path):
        """
        Write ``grasp_rows()`` to a Parquet file (needs pyarrow); return the number of rows.

        The file is written next to ``path`` and renamed over it, so a reader never sees a
        partial file. Column types: ``EXPORT_COLUMNS`` (NULL where the database has NULL).
        """
        import os
        import pyarrow
        import pyarrow.parquet
        types = {'str': pyarrow.string(), 'int': pyarrow.int64(), 'float': pyarrow.float64()}
        schema = pyarrow.schema([(name, types[kind]) for name, _, kind in EXPORT_COLUMNS])
        rows = self.grasp_rows()
        table = pyarrow.Table.from_pylist(rows, schema=schema)
        table = table.replace_schema_metadata({
            'format': DATABASE_FORMAT, 'schema_version': str(SCHEMA_VERSION),
            'source': os.path.basename(self.path)})
        temporary = f'{path}.partial'
        pyarrow.parquet.write_table(table, temporary)
        os.replace(temporary, path)
        return len(rows)

    def counts(self):
        """Return the number of rows of each table (objects, plans, grasps, failures)."""
        return {table: self.query(f'SELECT COUNT(*) FROM {table}')[0][0]
                for table in ('objects', 'plans', 'grasps', 'failures')}

    # ---- writing (one transaction per record) ----

    def write_plan(self, record):
        """
        Store one plan record of ``quadgrasp batch`` in one transaction; return its plan_id.

        ``record`` is the dict a batch task returns (``quadgrasp_ros.cli_batch``): ``object``
        (digest, object_id, source, scale, file_size, file_mtime_ns, mesh JSON, regions),
        ``gripper`` (name, hash, JSON), ``settings_hash``, ``settings`` (JSON), ``result``
        (the plan JSON's result entry, grasps and rotations included), ``planner_version``.
        A plan already stored under the same key is kept (returns None).
        """
        obj, result = record['object'], dict(record['result'])
        grasps = result.pop('grasps')
        rotations = record['rotations']
        mesh = obj['mesh']
        low, high = mesh['bounds']
        gripper = record['gripper']
        with self._lock, self._db:
            self._db.execute(
                'INSERT OR IGNORE INTO objects (digest, object_id, source, scale, '
                'input_vertices, input_faces, vertices, faces, regions, min_x, min_y, min_z, '
                'max_x, max_y, max_z, mesh_json) VALUES '
                '(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)',
                (obj['digest'], obj['object_id'], obj['source'], obj['scale'],
                 mesh['input_vertices'], mesh['input_faces'], mesh.get('vertices'),
                 mesh.get('faces'), obj['regions'], *low, *high,
                 json.dumps(mesh, allow_nan=False)))
            self._db.execute(
                'INSERT OR REPLACE INTO sources (source, scale, file_size, file_mtime_ns, '
                'digest) VALUES (?, ?, ?, ?, ?)', (obj['source'], obj['scale'],
                                                   obj['file_size'], obj['file_mtime_ns'],
                                                   obj['digest']))
            counts, timings = result['counts'], result['timings']
            cursor = self._db.execute(
                'INSERT OR IGNORE INTO plans (digest, object_id, gripper, gripper_hash, '
                'settings_hash, success, message, n_grasps, feasible, time_decomposition, '
                'time_planning, time_total, planner_version, settings_json, gripper_json, '
                'counts_json, timings_json, result_json) VALUES '
                '(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)',
                (obj['digest'], obj['object_id'], gripper['name'], gripper['hash'],
                 record['settings_hash'], int(bool(result['success'])), result['message'],
                 len(grasps), counts.get('feasible'), timings.get('decomposition'),
                 (timings.get('total') or 0.0) - (timings.get('decomposition') or 0.0),
                 timings.get('total'), record['planner_version'],
                 json.dumps(record['settings'], sort_keys=True, allow_nan=False),
                 json.dumps(gripper['json'], allow_nan=False),
                 json.dumps(counts, allow_nan=False), json.dumps(timings, allow_nan=False),
                 json.dumps(result, allow_nan=False)))
            if cursor.rowcount == 0:
                return None
            plan_id = cursor.lastrowid
            self._db.executemany(
                'INSERT INTO grasps (plan_id, rank, quality, epsilon, opening_width, '
                'surface_id, surface_type, x, y, z, qx, qy, qz, qw, min_grip_force, '
                'weight_margin, robustness, rotation_json, grasp_json) VALUES '
                '(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)',
                [(plan_id, g['rank'], g['quality'], g['epsilon'], g['opening_width'],
                  g['surface_id'], g['surface_type'], *g['position'], *g['quaternion_xyzw'],
                  g['min_grip_force'], g['weight_margin'], g['robustness'],
                  json.dumps(rotation), json.dumps(g, allow_nan=False))
                 for g, rotation in zip(grasps, rotations)])
            self._db.execute('DELETE FROM failures WHERE source = ? AND gripper = ? AND '
                             'gripper_hash = ? AND settings_hash = ?',
                             (obj['source'], gripper['name'], gripper['hash'],
                              record['settings_hash']))
        return plan_id

    def write_failure(self, failure):
        """Store (or replace) one failure of ``quadgrasp batch`` in one transaction."""
        with self._lock, self._db:
            self._db.execute(
                'INSERT OR REPLACE INTO failures (source, object_id, digest, gripper, '
                'gripper_hash, settings_hash, stage, error, planner_version, file_size, '
                'file_mtime_ns) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)',
                (failure['source'], failure['object_id'], failure.get('digest'),
                 failure['gripper'], failure['gripper_hash'], failure['settings_hash'],
                 failure['stage'], failure['error'], failure['planner_version'],
                 failure.get('file_size'), failure.get('file_mtime_ns')))


# ---- the node's hook ----

def serve_from_database(database, request, settings, gripper, params, outcome,
                        topic_digest=None):
    """
    Fill ``outcome`` from the database when it holds this request's plan; return True if so.

    The request's mesh (its content hash), else its ``object_id``, else the topic mesh's hash
    (``topic_digest``) is looked up with the request's gripper (``gripper``: the settings'
    with the request's overrides) and settings (``params``: the request's PlanParams in the
    mesh frame, as ``GraspService._plan`` builds them; ``settings.decomposition``). The
    outcome's result is the ``StoredPlan`` (grasps in the mesh frame: the response adapter
    applies ``mesh_pose``), its message ends with ``(from database)`` and ``cache_hit`` is
    True.
    """
    from quadgrasp_core.decomposition.meshes import mesh_digest
    from quadgrasp_core.serving.requests import Outcome
    names = []
    if request.vertices is not None:
        names.append(mesh_digest(request.vertices, request.faces))
    if request.object_id:
        names.append(request.object_id)
    if request.vertices is None and not request.object_id and topic_digest:
        names.append(topic_digest)
    key = settings_hash(params, settings.decomposition)
    for name in names:
        plan = database.lookup(name, gripper, key)
        if plan is None:
            continue
        outcome.result, outcome.gripper, outcome.e_n_model = plan, gripper, params.e_n_model
        outcome.label, outcome.n_faces = request.object_id or plan.object_id, plan.n_faces
        outcome.cache_hit, outcome.plan_cache_hit = True, True
        outcome.time_decomposition = 0.0
        if plan.grasps:
            outcome.code = Outcome.SUCCESS
            outcome.message = success_message(len(plan.grasps), plan.counts, plan.warning)
        else:
            outcome.code = (Outcome.NO_SUITABLE_SURFACE
                            if not plan.counts.get('surfaces_graspable', 0)
                            else Outcome.NO_FEASIBLE_GRASP)
            outcome.message = plan.message
        outcome.message += ' (from database)'
        return True
    return False
