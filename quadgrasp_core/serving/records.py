"""
The plan-record format: the JSON documents of a plan and its grasps, written and read here.

Writers (``grasp_json``, ``plan_result_json``, ``plan_document``, ...) make the documents of
``quadgrasp plan --json`` (README, "JSON output") and the records of the grasp database;
readers (``StoredGrasp.from_json``, ``StoredPlan``) turn stored documents back into what the
node's response and markers read of a ``Grasp`` / ``PlanResult``. No ROS here.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.grasping.approach import pregrasp_positions

#: Version of the plan document (``format: quadgrasp-plan``); fields are only added within a
#: version (``metrics`` per grasp was).
PLAN_VERSION = 1
#: Version of a cloud's plan document: version 1's fields per grasp, plus ``object_id`` and
#: ``observed``; ``scene`` and ``results[].object`` in place of ``results[].mesh``.
CLOUD_PLAN_VERSION = 2
#: The grasp keys of the built-in metrics in documents written before ``metrics``.
LEGACY_METRIC_KEYS = {'l1': 'quality_l1', 'linf': 'quality_linf', 'margin': 'weight_margin',
                      'robust': 'robustness'}


class DatabaseError(Exception):
    """A file that is not a grasp database of this version, or a bad record."""


def surface_name(surface_type):
    """Return the lower-case name of a SURFACE_* number ('elliptic_cylinder', ...)."""
    try:
        return SurfaceType(int(surface_type)).name.lower()
    except ValueError:
        return f'type_{int(surface_type)}'


# ---- writing ----

def json_number(value):
    """Return a float for JSON: None for inf or NaN."""
    value = float(value)
    return value if math.isfinite(value) else None


def json_vector(values):
    """Return a list of floats for JSON (None for non-finite entries)."""
    return [json_number(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def mesh_json(mesh, decomposition=None):
    """Return the JSON description of a loaded (and possibly cleaned) mesh."""
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    info = {
        'name': mesh.name,
        'source': mesh.source,
        'scale': mesh.scale,
        'input_vertices': int(len(mesh.vertices)),
        'input_faces': int(len(mesh.faces)),
        'bounds': [json_vector(low), json_vector(high)],
    }
    if decomposition is not None:
        clean = decomposition.mesh
        info['vertices'] = int(len(clean.vertices))
        info['faces'] = int(len(clean.faces))
        report = clean.report
        if dataclasses.is_dataclass(report):
            info['intake'] = {key: (value if isinstance(value, (bool, str)) else
                                    int(value) if isinstance(value, (int, np.integer)) else
                                    json_number(value) if isinstance(value, (float, np.floating))
                                    else str(value))
                              for key, value in dataclasses.asdict(report).items()}
    return info


def region_json(region):
    """Return the JSON object of one decomposition region (see the README)."""
    return {
        'id': int(region.id),
        'type': surface_name(region.surface_type),
        'type_id': int(region.surface_type),
        'faces': int(len(region.face_indices)),
        'area': json_number(region.area),
        'fit_error': json_number(region.fit_error),
        'centroid': json_vector(region.centroid),
        'center': json_vector(region.center),
        'axes': [json_vector(np.asarray(region.rotation)[:, k]) for k in range(3)],
        'semi_axes': json_vector(region.semi_axes),
        'length': json_number(region.length),
        'uvw': json_vector(region.uvw),
        'convex': bool(region.convex),
        'curvature_range': json_vector(region.curvature_range),
        'coefficients': json_vector(region.coefficients),
    }


def grasp_json(grasp, simulation=None):
    """Return the JSON object of one grasp (see the README), with its simulation if any."""
    rotation = np.asarray(grasp.rotation, dtype=np.float64)
    contacts = []
    for pad, contact in zip(('-y', '+y'), grasp.contacts):
        contacts.append({
            'pad': pad,
            'area': json_number(contact.area),
            'e_n': json_number(contact.e_n),
            'e_n_ciocarlie': json_number(contact.e_n_ciocarlie),
            'normal_force': json_number(contact.normal_force),
            'max_pressure': json_number(contact.max_pressure),
            'centroid': json_vector(contact.centroid),
            'normal': json_vector(contact.normal),
            'method': str(contact.method),
        })
    return {
        'rank': int(grasp.rank),
        'position': json_vector(grasp.position),
        'quaternion_xyzw': json_vector(grasp.quaternion_xyzw),
        'approach': json_vector(rotation[:, 2]),
        'closing': json_vector(rotation[:, 1]),
        'quality': json_number(grasp.quality),
        'quality_l1': json_number(grasp.quality_l1),
        'quality_linf': json_number(grasp.quality_linf),
        'opening_width': json_number(grasp.opening_width),
        'surface_id': int(grasp.surface_id),
        'surface_type': surface_name(grasp.surface_type),
        'surface_type_id': int(grasp.surface_type),
        'contacts': contacts,
        'ranking_metric': str(grasp.ranking_metric),
        'epsilon': json_number(grasp.epsilon),
        'pregrasp_distance': json_number(grasp.pregrasp_distance),
        'pregrasp_position': json_vector(pregrasp_positions(
            np.asarray(grasp.position)[None], rotation[None], grasp.pregrasp_distance)[0]),
        'approach_angle': json_number(grasp.approach_angle),
        'support_clearance': json_number(grasp.support_clearance),
        'min_grip_force': json_number(grasp.min_grip_force),
        'weight_margin': json_number(grasp.weight_margin),
        'robustness': json_number(grasp.robustness),
        'recommended_grip_force': json_number(grasp.recommended_grip_force),
        'metrics': {name: json_number(value) for name, value in grasp.metrics.items()},
        'simulation': None if simulation is None else simulation.to_dict(),
    }


def gripper_json(gripper):
    """Return the ``gripper`` object of the plan JSON: every field of the Gripper used."""
    return {key: (json_number(value) if isinstance(value, float) else value)
            for key, value in gripper.to_dict().items()}


def plan_result_json(mesh, decomposition, result, message, timings, simulations=None,
                     plane=None):
    """
    Return one entry of ``results`` of the plan JSON (see the README).

    Parameters
    ----------
    mesh : cli_io.LoadedMesh
        The mesh as loaded (scaled).
    decomposition : decomposition.Decomposition
        Its decomposition.
    result : grasping.results.PlanResult
        The plan.
    message : str
        ``"<k> grasps"`` or why there is none.
    timings : dict of str to float
        Seconds: ``decomposition``, ``postures``, ``quality``, ``total``, ...
    simulations : list or None
        One simulation result per grasp (``--simulate``), or None.
    plane : scene.SupportPlane or None
        The support plane planned against.

    """
    return {
        'mesh': mesh_json(mesh, decomposition),
        'success': bool(result.grasps),
        'message': message,
        'grasps': [grasp_json(g, sim) for g, sim in zip(
            result.grasps, simulations or [None] * len(result.grasps))],
        'mass': json_number(result.mass),
        'center_of_mass': json_vector(result.center_of_mass),
        'gravity': json_vector(result.gravity),
        'support_plane': None if plane is None else json_vector(plane.coefficients),
        'warning': result.warning,
        'counts': json_mapping(result.counts),
        'timings': json_mapping(timings),
        'decomposition_timings': json_mapping(decomposition.timings),
        'torque_scale': json_number(result.torque_scale),
    }


def json_mapping(mapping):
    """Return a dict of str -> int/float (JSON-safe) from a counts or timings mapping."""
    out = {}
    for key, value in dict(mapping).items():
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            out[str(key)] = int(value)
        else:
            out[str(key)] = json_number(value)
    return out


def plan_document(gripper_document, options, results):
    """Return the ``quadgrasp-plan`` document of ``plan_result_json`` entries (see the README)."""
    return {'format': 'quadgrasp-plan', 'version': PLAN_VERSION, 'gripper': gripper_document,
            'params': options, 'results': list(results)}


def cloud_result_json(plan, message):
    """
    Return one entry of ``results`` of a cloud plan document: one segmented object.

    ``plan`` is a ``clouds.planning.ObjectPlan``; every grasp carries ``observed``, the
    fraction of its contacts on seen surface, ``shadow`` the fraction on the unseen space
    (neither seen nor predicted by a quadric), and the object's ``object_id``.
    """
    item = plan.object
    result = plan.result
    grasps = []
    for grasp, observed, shadow in zip(plan.grasps, plan.observed, plan.shadow):
        entry = grasp_json(grasp)
        entry['object_id'] = int(item.id)
        entry['observed'] = json_number(observed)
        entry['shadow'] = json_number(shadow)
        grasps.append(entry)
    return {
        'object': {'id': int(item.id), 'centroid': json_vector(item.centroid),
                   'bounds': [json_vector(row) for row in item.bounds],
                   'points': int(len(item.points)),
                   'predicted_fraction': json_number(plan.completed.predicted_fraction),
                   'quadrics': [surface_name(r.surface_type) for r in plan.completed.confident]},
        'success': bool(grasps),
        'message': message,
        'grasps': grasps,
        'mass': json_number(math.nan if result is None else result.mass),
        'center_of_mass': json_vector(np.full(3, np.nan) if result is None
                                      else result.center_of_mass),
        'warning': '' if result is None else result.warning,
        'counts': {} if result is None else json_mapping(result.counts),
        'timings': {} if result is None else json_mapping(result.timings),
    }


def cloud_plan_document(gripper_document, options, cloud_plan, messages):
    """
    Return the ``quadgrasp-plan`` document of a cloud (version ``CLOUD_PLAN_VERSION``).

    ``scene`` holds the support plane [a, b, c, d] in the cloud frame (normal towards the
    sensor), the viewpoint, the objects found, the points per stage and the timings;
    ``results`` one entry per planned object (``cloud_result_json``), ``messages`` theirs.
    """
    segmented = cloud_plan.segmented
    return {
        'format': 'quadgrasp-plan', 'version': CLOUD_PLAN_VERSION, 'input': 'cloud',
        'gripper': gripper_document, 'params': options,
        'scene': {'support_plane': json_vector(segmented.support.coefficients),
                  'viewpoint': json_vector(segmented.cloud.viewpoint),
                  'objects': len(segmented.objects),
                  'points': json_mapping(segmented.counts),
                  'timings': json_mapping(cloud_plan.timings)},
        'results': [cloud_result_json(plan, message)
                    for plan, message in zip(cloud_plan.plans, messages)],
    }


def object_record(digest, object_id, mesh, decomposition, file_size=None, file_mtime_ns=None):
    """
    Return the ``object`` of a database record: the mesh's digest, name, source and JSON.

    ``mesh``: anything with ``name``, ``source``, ``scale``, ``vertices``, ``faces`` (a
    ``cli_io.LoadedMesh``); ``file_size`` and ``file_mtime_ns``: of its file (None for
    built-ins), for the resume check.
    """
    return {'digest': digest, 'object_id': object_id, 'source': mesh.source,
            'scale': mesh.scale, 'file_size': file_size, 'file_mtime_ns': file_mtime_ns,
            'regions': len(decomposition.regions), 'mesh': mesh_json(mesh, decomposition)}


def plan_record(obj, settings, key, gripper, gripper_digest, result_entry, grasps, version):
    """
    Return one plan record of the grasp database (what ``GraspDatabase.write_plan`` stores).

    ``obj``: ``object_record``; ``settings``, ``key``: ``plan_keys.settings_dict`` (with the
    command's ``options``) and ``settings_hash``; ``gripper`` and its ``gripper_hash``;
    ``result_entry``: ``plan_result_json``; ``grasps``: the plan's grasps (their exact
    rotations are stored); ``version``: the planner version string.
    """
    return {'kind': 'plan', 'object': obj, 'settings_hash': key, 'settings': settings,
            'gripper': {'name': gripper.name, 'hash': gripper_digest,
                        'json': gripper_json(gripper)},
            'result': result_entry,
            'rotations': [np.asarray(g.rotation, dtype=np.float64).tolist() for g in grasps],
            'planner_version': version}


# ---- reading ----

def metrics_of(document):
    """
    Return ``{name: value}`` of a grasp document's metrics (NaN for null).

    Documents written before ``metrics`` was added hold the built-ins under their own keys
    (``LEGACY_METRIC_KEYS``).
    """
    if 'metrics' in document:
        return {str(k): _number(v) for k, v in document['metrics'].items()}
    return {name: _number(document.get(key)) for name, key in LEGACY_METRIC_KEYS.items()}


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
    recommended_grip_force: float
    document: dict
    metrics: dict = dataclasses.field(default_factory=dict)

    @property
    def known_metrics(self):
        """Return ``metrics`` (a stored grasp has every value it will have)."""
        return self.metrics

    @classmethod
    def from_json(cls, document, rotation):
        """Return the grasp of its plan JSON object and its (3, 3) rotation."""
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
            robustness=_number(document['robustness']),
            recommended_grip_force=_number(document.get('recommended_grip_force')),
            document=document,
            metrics=metrics_of(document))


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

    @classmethod
    def from_json(cls, result, grasps, **row):
        """
        Return the plan of its plan JSON result entry (without grasps) and its stored grasps.

        ``row``: the database columns ``plan_id, digest, object_id, gripper, settings_hash,
        success, message, planner_version``. ``result['grasps']`` is set to their documents.
        """
        result['grasps'] = [g.document for g in grasps]
        return cls(
            grasps=grasps, counts=dict(result['counts']),
            timings={k: _number(v) for k, v in result['timings'].items()},
            mass=_number(result['mass']),
            center_of_mass=np.array([_number(v) for v in result['center_of_mass']]),
            gravity=np.array([_number(v) for v in result['gravity']]),
            torque_scale=_number(result['torque_scale']), warning=result['warning'],
            result_document=result,
            n_faces=int(result['mesh'].get('faces', result['mesh']['input_faces'])), **row)
