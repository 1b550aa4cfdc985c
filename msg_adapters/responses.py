"""
Fill ``quadgrasp_interfaces/srv/PlanGrasps`` responses from core outcomes and read them back.

``fill_response`` writes a core ``serving.requests.PlanOutcome`` into a response, applying
the mesh pose, and ``fill_object_ids`` the object of every grasp of a cloud plan;
``response_arrays`` reads a response back into numpy arrays (clients, tests);
``RESULT_NAMES`` names the result codes for log lines.
"""

import array
import math

from msg_adapters.poses import pose_array_arrays
from msg_adapters.poses import pose_array_msg
from msg_adapters.poses import quaternions_from_matrices
from msg_adapters.poses import rotation_matrices
from msg_adapters.poses import transformed_poses
import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.approach import pregrasp_positions
from quadgrasp_core.grasping.metrics import METRICS
from quadgrasp_core.grasping.rejections import COUNT_KEYS
from quadgrasp_interfaces.srv import PlanGrasps

#: Names of the RESULT_* codes, by value (for log lines).
RESULT_NAMES = {
    getattr(PlanGrasps.Response, name): name[len('RESULT_'):]
    for name in dir(PlanGrasps.Response) if name.startswith('RESULT_')
}
# Count fields shared by the response and ``PlanResult.counts`` (all but ``feasible``).
_COUNT_FIELDS = tuple(key for key in COUNT_KEYS if key != 'feasible')


def fill_object_ids(response, object_ids, objects_found):
    """
    Write the object of every grasp and the number of objects found into a response.

    Parameters
    ----------
    response : PlanGrasps.Response
        Filled in place (``object_ids``, ``objects_found``); its grasps already written.
    object_ids : (k,) array_like of int
        Segmented object of each grasp of ``response.grasps`` (-1: a mesh request).
    objects_found : int
        Number of objects the segmentation found (0 for a mesh request).

    Returns
    -------
    PlanGrasps.Response
        The same response.

    Raises
    ------
    ParameterError
        When the ids do not align with the grasps or are not in [-1, objects_found).

    """
    ids = np.asarray(object_ids, dtype=np.int64).reshape(-1)
    found = int(objects_found)
    if ids.size != len(response.grasps.poses):
        raise ParameterError(f'{ids.size} object ids for {len(response.grasps.poses)} grasps; '
                             'give one per grasp')
    if found < 0 or ((ids < -1) | (ids >= found)).any():
        raise ParameterError(f'object ids {np.unique(ids).tolist()} must be -1 (a mesh) or in '
                             f'[0, objects_found) for objects_found = {found}')
    response.object_ids = array.array('i', ids.astype(np.int32).tobytes())
    response.objects_found = found
    return response


def fill_response(response, outcome, header):
    """
    Write a core ``PlanOutcome`` into a ``PlanGrasps`` response.

    Parameters
    ----------
    response : PlanGrasps.Response
        Filled in place: success, code, message, grasps (the outcome's mesh pose applied),
        aligned arrays, counts, cache flag and timings.
    outcome : quadgrasp_core.serving.requests.PlanOutcome
        What the request came to; its ``result`` holds the grasps in the mesh frame.
    header : std_msgs.msg.Header
        Header of the returned pose array (the request's).

    Returns
    -------
    PlanGrasps.Response
        The same response.

    """
    result = outcome.result
    grasps = list(result.grasps) if result is not None else []
    if grasps:
        positions = np.array([g.position for g in grasps], dtype=np.float64)
        rotations = np.array([g.rotation for g in grasps], dtype=np.float64)
        positions, rotations = transformed_poses(positions, rotations, outcome.translation,
                                                 outcome.rotation)
        quaternions = quaternions_from_matrices(rotations)
    else:
        positions, quaternions = np.zeros((0, 3)), np.zeros((0, 4))
    response.success = bool(outcome.success)
    response.result_code = int(outcome.code)
    response.message = outcome.message
    response.grasps = pose_array_msg(positions, quaternions, header)
    response.qualities = array.array('d', [float(g.quality) for g in grasps])
    response.opening_widths = array.array('d', [float(g.opening_width) for g in grasps])
    response.surface_ids = array.array('I', [int(g.surface_id) for g in grasps])
    response.surface_types = array.array('B', [int(g.surface_type) for g in grasps])
    response.contact_areas = array.array(
        'd', [float(c.area) for g in grasps for c in g.contacts])
    e_n_field = 'e_n_ciocarlie' if outcome.e_n_model == 'ciocarlie' else 'e_n'
    response.eccentricities = array.array(
        'd', [float(getattr(c, e_n_field)) for g in grasps for c in g.contacts])
    if grasps:
        distances = np.array([g.pregrasp_distance for g in grasps], dtype=np.float64)
        pregrasps = pregrasp_positions(positions, rotations, distances)
    else:
        distances, pregrasps = np.zeros(0), np.zeros((0, 3))
    response.pregrasps = pose_array_msg(pregrasps, quaternions, header)
    response.pregrasp_distances = array.array('d', distances.tolist())
    response.ranking_metric = grasps[0].ranking_metric if grasps else ''
    for field, attribute in (('epsilons', 'epsilon'), ('approach_angles', 'approach_angle'),
                             ('support_clearances', 'support_clearance'),
                             ('min_grip_forces', 'min_grip_force'),
                             ('weight_margins', 'weight_margin'), ('robustness', 'robustness'),
                             ('recommended_grip_forces', 'recommended_grip_force')):
        setattr(response, field, array.array('d', [float(getattr(g, attribute))
                                                   for g in grasps]))
    response.metric_names, values = metric_arrays(grasps)
    response.metric_values = array.array('d', values.reshape(-1).tolist())
    response.mass = float(result.mass) if result is not None else 0.0
    counts = result.counts if result is not None else {}
    for name in _COUNT_FIELDS:
        setattr(response, name, int(counts.get(name, 0)))
    timings = result.timings if result is not None else {}
    response.cache_hit = bool(outcome.cache_hit)
    response.time_decomposition = float(outcome.time_decomposition)
    response.time_postures = float(timings.get('postures', 0.0))
    response.time_quality = float(timings.get('quality', 0.0))
    response.time_total = float(outcome.time_total)
    if outcome.object_ids is not None and len(outcome.object_ids) == len(grasps):
        return fill_object_ids(response, outcome.object_ids, outcome.objects_found)
    return fill_object_ids(response, np.full(len(grasps), -1), 0)


def metric_arrays(grasps):
    """
    Return the registered metric names and the values of every grasp.

    ``grasps``: ``Grasp`` or ``records.StoredGrasp`` (anything with ``known_metrics``, a dict
    of name to value: nothing is computed here, so the epsilon variant the grasps were not
    ranked by is NaN). Returns ``(names, values)``: the names of ``metrics.METRICS`` in
    registration order and a (len(grasps), len(names)) float64 array (NaN where a grasp has
    no value), row-major as the response's ``metric_values``.
    """
    names = list(METRICS.names())
    values = np.full((len(grasps), len(names)), np.nan)
    for i, grasp in enumerate(grasps):
        metrics = grasp.known_metrics
        for j, name in enumerate(names):
            values[i, j] = float(metrics.get(name, math.nan))
    return names, values


def response_arrays(response):
    """
    Return the grasps of a response as numpy arrays.

    Parameters
    ----------
    response : PlanGrasps.Response
        A response.

    Returns
    -------
    dict
        ``positions (k, 3) float64 m``, ``quaternions (k, 4) float64 (x, y, z, w)``,
        ``rotations (k, 3, 3) float64``, ``qualities (k,)``, ``opening_widths (k,) m``,
        ``surface_ids (k,) int64``, ``surface_types (k,) int64``,
        ``contact_areas (k, 2) m^2``, ``eccentricities (k, 2) m``, ``object_ids (k,) int64``
        (-1: a mesh request).

    """
    positions, quaternions = pose_array_arrays(response.grasps)
    return {
        'positions': positions,
        'quaternions': quaternions,
        'rotations': rotation_matrices(quaternions).reshape(-1, 3, 3),
        'qualities': np.array(response.qualities, dtype=np.float64),
        'opening_widths': np.array(response.opening_widths, dtype=np.float64),
        'surface_ids': np.array(response.surface_ids, dtype=np.int64),
        'surface_types': np.frombuffer(bytes(response.surface_types), dtype=np.uint8).astype(
            np.int64),
        'contact_areas': np.array(response.contact_areas, dtype=np.float64).reshape(-1, 2),
        'eccentricities': np.array(response.eccentricities, dtype=np.float64).reshape(-1, 2),
        'object_ids': np.array(response.object_ids, dtype=np.int64),
    }
