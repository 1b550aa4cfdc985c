"""
The key of a stored plan: canonical settings, their hashes, the gripper's hash.

``plan_key(params, gripper, decomposition, support, obstacles)`` is the gripper's name, the
hash of the gripper's fields (``gripper_hash``) and the hash of the planner and decomposition
settings with the scene's support plane and obstacles (``settings_hash``), computed from their
values after the defaults the planner applies (gravity None is -z, or against the support
plane's normal), so the node's parameters and the batch's command line give the same hash for
the same plan. ``digest`` hashes any JSON document.
"""

import dataclasses
import hashlib
import json
import math

import numpy as np
from quadgrasp_core.decomposition import DecompositionParams
from quadgrasp_core.serving.records import DatabaseError

# Significant digits of the floats in the settings hash: far below any physical effect, above
# the round-off of bringing a request's context into the mesh frame (CONTEXT_DIGITS = 12).
SETTINGS_DIGITS = 12


def canonical(value):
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
        return sorted(canonical(v) for v in value)
    if hasattr(value, 'normal') and hasattr(value, 'offset'):  # a SupportPlane
        return {'normal': canonical(tuple(value.normal)), 'offset': canonical(value.offset)}
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [canonical(v) for v in value.tolist()]
    if isinstance(value, (tuple, list)):
        return [canonical(v) for v in value]
    if dataclasses.is_dataclass(value):
        return {f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}
    raise DatabaseError(f'setting of type {type(value).__name__} has no canonical form')


# PlanParams fields added after plans were stored, with the value that plans them as before:
# left out of the settings at that value, so the hashes of stored plans stay.
_LATER_FIELDS = {'auto_grip_force': False, 'contact_depth': 'fixed'}
_NONE = object()


def settings_dict(params, decomposition=None, support=None, obstacles=()):
    """
    Return the canonical settings of a plan: every PlanParams and DecompositionParams field.

    Parameters
    ----------
    params : grasping.params.PlanParams
        In the mesh frame. ``gravity`` None is replaced by what the planner uses (against the
        support plane's normal, else -z), so both spellings give the same settings.
    decomposition : decomposition.DecompositionParams, optional
        None: the defaults (what ``GraspableObject.from_mesh`` uses without parameters).
    support : scene.SupportPlane or None
        The scene's support plane (mesh frame), stored under ``support_plane``.
    obstacles : tuple of scene.Obstacle
        The scene's obstacles, stored by content under ``obstacles`` (absent when none, so
        the hashes of stored plans stay).

    """
    plan = {f.name: canonical(getattr(params, f.name)) for f in dataclasses.fields(params)
            if _LATER_FIELDS.get(f.name, _NONE) != getattr(params, f.name)}
    plan['support_plane'] = canonical(support)
    if obstacles:
        plan['obstacles'] = [obstacle.digest for obstacle in obstacles]
    if params.gravity is None:
        gravity = ((0.0, 0.0, -1.0) if support is None
                   else tuple(-float(v) for v in support.normal))
        plan['gravity'] = canonical(gravity)
    return {'plan': plan,
            'decomposition': canonical(decomposition or DecompositionParams())}


def digest(document):
    """Return the 32-hex-digit BLAKE2b of a JSON document (sorted keys, no spaces)."""
    text = json.dumps(document, sort_keys=True, separators=(',', ':'), allow_nan=False)
    return hashlib.blake2b(text.encode('utf-8'), digest_size=16).hexdigest()


def settings_hash(params, decomposition=None, support=None, obstacles=()):
    """Return the hash of ``settings_dict(...)`` of the same arguments (32 hex digits)."""
    return digest(settings_dict(params, decomposition, support, obstacles))


def gripper_hash(gripper):
    """Return the hash of every field of a ``gripper.Gripper`` (32 hex digits)."""
    return digest(canonical(gripper.to_dict()))


def plan_key(params, gripper, decomposition=None, support=None, obstacles=()):
    """Return ``(gripper name, gripper hash, settings hash)``: the key of a plan of an object."""
    return gripper.name, gripper_hash(gripper), settings_hash(params, decomposition, support,
                                                              obstacles)
