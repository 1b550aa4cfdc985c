"""
The grasp database of ``quadgrasp batch``: writing and reading one SQLite file.

No ROS here. The layout is ``database_schema`` (docs/batch.md): objects, their source files,
plans keyed by ``plan_keys.plan_key(params, gripper, decomposition, support, obstacles)``,
their grasps (the plan JSON grasp of ``records.grasp_json`` with the scalar columns a query
needs), every registered metric of each grasp (``grasp_metrics``) and failures.
``GraspDatabase(path).lookup(...)`` returns a ``records.StoredPlan`` (grasps in the mesh frame)
or None; ``serve_from_database`` fills a ``serving.requests.PlanOutcome`` from it (the node's
hook).
"""

import json
import os
import sqlite3
import threading

from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.grasping.rejections import success_message
from quadgrasp_core.serving import records
from quadgrasp_core.serving.database_schema import DATABASE_FORMAT, EXPORT_COLUMNS, SCHEMA
from quadgrasp_core.serving.database_schema import SCHEMA_VERSION
from quadgrasp_core.serving.plan_keys import gripper_hash, settings_hash
from quadgrasp_core.serving.records import DatabaseError, StoredGrasp, StoredPlan
from quadgrasp_core.serving.requests import Outcome

__all__ = ['DatabaseError', 'GraspDatabase', 'serve_from_database']

# Schema versions an opening for writing migrates to ``SCHEMA_VERSION`` (``_migrate``).
_MIGRATED_VERSIONS = ('1', '2')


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
            if not readonly and meta.get('format') == DATABASE_FORMAT and \
                    meta.get('schema_version') in _MIGRATED_VERSIONS:
                self._migrate(meta['schema_version'])
                meta['schema_version'] = str(SCHEMA_VERSION)
        except sqlite3.DatabaseError as error:
            raise DatabaseError(f'{self.path} is not a grasp database: {error}') from error
        if meta.get('format') != DATABASE_FORMAT or \
                meta.get('schema_version') != str(SCHEMA_VERSION):
            hint = (f' (version {meta["schema_version"]}: open it once for writing, e.g. with '
                    'quadgrasp batch --out, to migrate it)'
                    if meta.get('schema_version') in _MIGRATED_VERSIONS else '')
            raise DatabaseError(f'{self.path} is not a grasp database of schema version '
                                f'{SCHEMA_VERSION} (meta: {meta}){hint}')
        self._db.execute('PRAGMA foreign_keys = ON')

    def _migrate(self, version):
        """
        Bring a version 1 or 2 file to ``SCHEMA_VERSION`` from its stored grasps' JSON.

        Version 2 added ``grasp_metrics``, version 3 the ``recommended_grip_force`` column
        (NULL for grasps planned before it).
        """
        with self._db:
            rows = self._db.execute('SELECT plan_id, rank, grasp_json FROM grasps').fetchall()
            if version == '1':
                self._db.executemany(
                    'INSERT OR IGNORE INTO grasp_metrics (plan_id, rank, metric, value) '
                    'VALUES (?, ?, ?, ?)',
                    [(plan_id, rank, name, value) for plan_id, rank, text in rows
                     for name, value in _metric_rows(json.loads(text))])
            columns = {row[1] for row in self._db.execute('PRAGMA table_info(grasps)')}
            if 'recommended_grip_force' not in columns:
                self._db.execute('ALTER TABLE grasps ADD COLUMN recommended_grip_force REAL')
            self._db.executemany(
                'UPDATE grasps SET recommended_grip_force = ? WHERE plan_id = ? AND rank = ?',
                [(json.loads(text).get('recommended_grip_force'), plan_id, rank)
                 for plan_id, rank, text in rows])
            self._db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'",
                             (str(SCHEMA_VERSION),))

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
        stored = {}
        for rank, metric, value in self.query(
                'SELECT rank, metric, value FROM grasp_metrics WHERE plan_id = ?', (plan_id,)):
            stored.setdefault(rank, {})[metric] = value
        grasps = []
        for rank, document, rotation in self.query(
                'SELECT rank, grasp_json, rotation_json FROM grasps WHERE plan_id = ? '
                'ORDER BY rank', (plan_id,)):
            document = json.loads(document)
            if rank in stored:  # the table is the record of every metric (also migrated ones)
                document['metrics'] = stored[rank]
            grasps.append(StoredGrasp.from_json(document, json.loads(rotation)))
        return StoredPlan.from_json(
            result, grasps, plan_id=plan_id, digest=digest, object_id=object_id, gripper=name,
            settings_hash=settings, success=bool(success), message=message,
            planner_version=version)

    def plan_document(self, digest_or_object_id, gripper, settings_digest):
        """Return the ``quadgrasp plan --json`` document of one stored plan, or None."""
        plan = self.lookup(digest_or_object_id, gripper, settings_digest)
        if plan is None:
            return None
        (settings_text, gripper_text), = self.query(
            'SELECT settings_json, gripper_json FROM plans WHERE plan_id = ?', (plan.plan_id,))
        settings = json.loads(settings_text)
        return records.plan_document(json.loads(gripper_text), settings.get('options', {}),
                                     [plan.result_document])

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
                'weight_margin, robustness, recommended_grip_force, rotation_json, '
                'grasp_json) VALUES '
                '(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)',
                [(plan_id, g['rank'], g['quality'], g['epsilon'], g['opening_width'],
                  g['surface_id'], g['surface_type'], *g['position'], *g['quaternion_xyzw'],
                  g['min_grip_force'], g['weight_margin'], g['robustness'],
                  g['recommended_grip_force'],
                  json.dumps(rotation), json.dumps(g, allow_nan=False))
                 for g, rotation in zip(grasps, rotations)])
            self._db.executemany(
                'INSERT INTO grasp_metrics (plan_id, rank, metric, value) VALUES (?, ?, ?, ?)',
                [(plan_id, g['rank'], name, value)
                 for g in grasps for name, value in _metric_rows(g)])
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


def _metric_rows(grasp_document):
    """Return ``(metric, value or None)`` pairs of a grasp document (``records.metrics_of``)."""
    return [(name, value if value == value else None)
            for name, value in records.metrics_of(grasp_document).items()]


# ---- the node's hook ----

def serve_from_database(database, request, settings, gripper, params, outcome,
                        topic_digest=None, support=None):
    """
    Fill ``outcome`` from the database when it holds this request's plan; return True if so.

    The request's mesh (its content hash), else its ``object_id``, else the topic mesh's hash
    (``topic_digest``) is looked up with the request's gripper (``gripper``: the settings'
    with the request's overrides) and settings (``params``: the request's PlanParams in the
    mesh frame, as ``GraspService._plan`` builds them, ``support`` its support plane in the
    mesh frame, the request's obstacles; ``settings.decomposition``). The
    outcome's result is the ``StoredPlan`` (grasps in the mesh frame: the response adapter
    applies ``mesh_pose``), its message ends with ``(from database)`` and ``cache_hit`` is
    True.
    """
    names = []
    if request.vertices is not None:
        names.append(mesh_digest(request.vertices, request.faces))
    if request.object_id:
        names.append(request.object_id)
    if request.vertices is None and not request.object_id and topic_digest:
        names.append(topic_digest)
    key = settings_hash(params, settings.decomposition, support, request.obstacles)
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
