"""The JSON documents of ``quadgrasp segment`` and ``quadgrasp plan`` (see the README)."""

import dataclasses
import math

import numpy as np
from quadgrasp_core.grasping.approach import pregrasp_positions
from quadgrasp_ros.cli_io import surface_name

#: Version of the JSON documents written by ``segment`` and ``plan``.
JSON_VERSION = 1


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
    plane : grasping.support.SupportPlane or None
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


def input_face_labels(decomposition, input_faces):
    """Return the region id of every input face (-1 where intake dropped the face)."""
    labels = np.full(input_faces, -1, dtype=np.int64)
    source = np.asarray(decomposition.mesh.source_faces, dtype=np.int64)
    labels[source] = np.asarray(decomposition.face_labels, dtype=np.int64)
    return labels
