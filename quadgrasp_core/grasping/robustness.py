"""
Robust quality: the fraction of perturbed executions under which a grasp still holds.

Dex-Net's robust quality (the expectation of a quality over object pose and friction
uncertainty) with this planner's contact model. For each grasp, ``params.robust_samples``
samples of:

- the object's pose relative to the gripper: an offset of the grasp centre, each axis normal
  with standard deviation ``params.position_sigma`` (metres), and a rotation about the grasp
  centre by a rotation vector, each axis normal with ``params.angle_sigma`` (radians). The
  rotation also turns gravity relative to the object (the robot commands the gripper in the
  world, so gravity is fixed relative to the gripper and the object is what is off);
- the friction coefficient: ``mu (1 + params.friction_sigma z)``, z standard normal, clipped
  below at ``MIN_FRICTION_FACTOR mu``.

A sample passes when, after re-closing the pads on the mesh from the perturbed pose
(``ObjectGeometry.close_pads``, which re-centres the gripper along its closing axis as the
fingers of a coupled gripper do):

1. both pads touch the mesh and the touch width lies within the stroke (at most
   ``max_opening``, and at least ``min_opening`` once both pads are pressed ``indentation``);
2. both pads' mesh contact patches (``MeshContact.patches``, the planner's pad geometry at
   ``SAMPLE_MESH_RESOLUTION``, always the mesh model) are in contact with a positive area and
   a finite, positive e_n (of ``params.e_n_model``);
3. neither finger (with its closing sweep) nor the palm (with its approach corridor) meets
   the mesh (``ObjectGeometry.collides``, the planner's collision model), and no gripper part
   meets the scene's obstacles (``Scene.collision_geometries``: fingers at the sample's touch
   width, the palm with the standoff corridor behind it, as ``ranking`` checks the nominal
   pose). A sample pushed into an obstacle fails, so grasps near one lose robustness;
4. the contacts hold the weight over the gravity cone at ``gripper.grip_force`` with the
   sample's friction (``weight.contact_grip_forces``, coupled fingers), the patches' e_n and
   centroids, after re-seating: the two centroids are moved onto their common normal line
   through their midpoint. A free object squeezed between pads that are tilted a few degrees
   against a flat face (touching near opposite pad ends) turns into the pads rather than
   being tipped out, which the rigid model at the perturbed pose would call a failure
   (squeeze torque beyond friction) on every flat face.

Not re-checked: which region the pads land on and the curvature threshold (the planner's
modelling choices, not physical failures), the support plane and approach limits (a perturbation
of a few millimetres does not change them materially).

Samples are seeded per grasp from ``(params.seed, surface_id, candidate_index)``
(``numpy.random.SeedSequence``), so a grasp's score does not depend on which other grasps are
scored or in what order.

Cost (bench: ``bench/bench_physics.py --robust-cost``): a batch of ``BATCH_GRASPS`` grasps
runs the ray casts of pad closing and contact patches for all its samples at once (the patches
as arrays, ``MeshContact.patch_arrays``); the collision checks are per sample. On a 16k-face
YCB scan, 10 candidates x 16 samples take about 0.03 s on one core (see docs/holding.md,
"Robustness"): that is why only the leading ``params.robust_candidates`` candidates by weight
margin are scored.
"""

import math
import time

import numpy as np
from quadgrasp_core.errors import ParameterError, PlanningTimeout
from quadgrasp_core.grasping import weight
from quadgrasp_core.grasping.approach import standoff_of
from quadgrasp_core.grasping.contact.patches import e_n_field, usable_pairs
from quadgrasp_core.scene import Scene
from scipy.spatial.transform import Rotation

#: Samples between two deadline checks in the per-sample collision loop.
CHECK_EVERY = 16
#: Grasps whose samples are evaluated in one batch (the deadline is checked between batches).
BATCH_GRASPS = 4
#: Cells per pad of the samples' mesh contact patches (the planner uses 24 x 24,
#: ``contact.mesh.DEFAULT_MESH_RESOLUTION``): a quarter of the rays, the patch integrals
#: (exact for the field's linear model per cell) within a few per cent, which moves a sample's
#: minimum grip force by as much; the contact patches are most of the cost.
SAMPLE_MESH_RESOLUTION = (12, 12)
#: A sampled friction coefficient is at least this fraction of the nominal one.
MIN_FRICTION_FACTOR = 0.05


def sample_perturbations(grasp, params):
    """
    Return the perturbations of one grasp: offsets (s, 3) m, rotations (s, 3, 3), factors (s,).

    Seeded by ``(params.seed, grasp.surface_id, grasp.candidate_index)``; ``s`` is
    ``params.robust_samples``. The rotations are about the grasp centre in the mesh frame, the
    factors multiply the friction coefficient.
    """
    s = params.robust_samples
    rng = np.random.default_rng(np.random.SeedSequence(
        [int(params.seed), int(grasp.surface_id), int(grasp.candidate_index)]))
    offsets = rng.normal(0.0, 1.0, (s, 3)) * params.position_sigma
    turns = rng.normal(0.0, 1.0, (s, 3)) * params.angle_sigma
    factors = np.maximum(1.0 + params.friction_sigma * rng.normal(0.0, 1.0, s),
                         MIN_FRICTION_FACTOR)
    return offsets, Rotation.from_rotvec(turns).as_matrix(), factors


def robustness(grasps, scene, gripper, params, context, deadline=math.inf):
    """
    Return (k,) float64 in [0, 1]: the fraction of perturbed samples under which each grasp holds.

    Parameters
    ----------
    grasps : sequence of results.Grasp
        The grasps to score (mesh frame; their ``position`` is the grasp centre at touch).
    scene : scene.Scene
        The scene they were planned in: its target (``geometry``, ``mesh_contact``) and the
        geometry no gripper part may meet (``collision_geometries``).
    gripper : gripper.Gripper
        The gripper (stroke, pads, collision boxes, ``grip_force``, friction).
    params : params.PlanParams
        ``robust_samples``, ``position_sigma``, ``angle_sigma``, ``friction_sigma``, ``seed``,
        ``e_n_model`` and ``friction_edges``.
    context : weight.WeightContext
        The load (mass, centre of mass, gravity cone).
    deadline : float
        ``time.perf_counter()`` value after which ``PlanningTimeout`` is raised (checked
        between batches and stages).

    Returns
    -------
    (k,) float64
        Passing samples / ``params.robust_samples`` (see the module docstring).

    """
    if not isinstance(scene, Scene):
        raise ParameterError(f'scene must be a scene.Scene, got {type(scene).__name__}')
    grasps = list(grasps)
    scores = np.zeros(len(grasps))
    for start in range(0, len(grasps), BATCH_GRASPS):
        _check(deadline)
        batch = grasps[start:start + BATCH_GRASPS]
        passed = _passing(batch, scene, gripper, params, context, deadline)
        scores[start:start + len(batch)] = passed.mean(axis=1)
    return scores


def _check(deadline):
    if time.perf_counter() > deadline:
        raise PlanningTimeout('planning ran out of its budget while estimating the robustness '
                              'of the leading grasps; give a longer timeout or fewer '
                              'robust_candidates / robust_samples')


def _passing(batch, scene, gripper, params, context, deadline):
    """Return (b, s) bool: which samples of each grasp of a batch pass (module docstring)."""
    graspable = scene.graspable
    s = params.robust_samples
    b = len(batch)
    offsets, turns, factors = zip(*(sample_perturbations(g, params) for g in batch))
    offsets = np.concatenate(offsets)
    turns = np.concatenate(turns)
    factors = np.concatenate(factors)
    centres = np.repeat(np.array([g.position for g in batch], dtype=np.float64), s, axis=0)
    nominal = np.repeat(np.array([g.rotation for g in batch], dtype=np.float64), s, axis=0)
    rotations = turns @ nominal
    positions = centres + offsets
    n = b * s
    d = gripper.indentation_depth

    # 1. Re-close the pads on the mesh.
    closed = graspable.geometry.close_pads(gripper, positions, rotations, deadline=deadline)
    width = closed['width']
    ok = (np.all(np.isfinite(closed['offset']), axis=1) & np.isfinite(width)
          & (width <= gripper.max_opening) & (width - 2.0 * d >= gripper.min_opening))
    _check(deadline)

    # 2. Contact patches of both pads at the new touch pose (planner._pad_frames).
    rows = np.flatnonzero(ok)
    points = np.full((n, 2, 3), np.nan)
    normals = np.zeros((n, 2, 3))
    e_n = np.full((n, 2), np.nan)
    if len(rows):
        y = rotations[rows, :, 1]
        x = rotations[rows, :, 0]
        half = 0.5 * width[rows, None]
        pad_centres = np.stack([closed['position'][rows] - half * y,
                                closed['position'][rows] + half * y], axis=1)
        pad_normals = np.stack([y, -y], axis=1)
        pad_xs = np.stack([x, x], axis=1)
        patches = graspable.mesh_contact.patch_arrays(
            pad_centres.reshape(-1, 3), pad_normals.reshape(-1, 3), pad_xs.reshape(-1, 3),
            (gripper.pad_width, gripper.pad_length), d, gripper.pad_stiffness,
            resolution=SAMPLE_MESH_RESOLUTION, deadline=deadline)
        values = getattr(patches, e_n_field(params.e_n_model)).reshape(-1, 2)
        touching = usable_pairs(patches.in_contact, patches.area, values)
        held = rows[touching]
        points[held] = patches.centroid.reshape(-1, 2, 3)[touching]
        normals[held] = patches.normal.reshape(-1, 2, 3)[touching]
        e_n[held] = values[touching]
        ok[rows[~touching]] = False
    _check(deadline)

    # 3. Fingers and palm against the object, then the obstacles (per sample; the cheapest
    # first: only samples still passing).
    geometry = graspable.geometry
    obstacles = scene.collision_geometries()
    standoff = standoff_of(gripper, params)
    for count, row in enumerate(np.flatnonzero(ok)):
        if count % CHECK_EVERY == 0:
            _check(deadline)
        pose = (gripper, closed['position'][row], rotations[row], width[row])
        if geometry.collides(*pose, clearance=d) or any(
                obstacle.collides(*pose, clearance=0.0, approach_length=standoff)
                for obstacle in obstacles):
            ok[row] = False
    _check(deadline)

    # 4. The weight at the gripper's force, with the sample's friction. The problem is turned
    # by the inverse of the sample's rotation about its grasp centre, so that gravity (fixed
    # relative to the gripper) keeps its nominal directions.
    rows = np.flatnonzero(ok)
    if len(rows):
        back = np.transpose(turns[rows], (0, 2, 1))
        pivot = positions[rows]

        def turn(vectors):
            return np.einsum('bij,bkj->bki', back, vectors)

        # Re-seating: squeezed between the pads, a free object turns until the line of the
        # squeeze runs through both patch centroids (soft pads tilted a few degrees on a flat
        # face touch near opposite pad ends; the object then rotates into the pads instead of
        # being tipped out), so the centroids are moved onto their common normal line through
        # their midpoint, keeping the weight's lever arm to that midpoint.
        middle = points[rows].mean(axis=1)
        axis = normals[rows, 0]
        along = np.einsum('bkj,bj->bk', points[rows] - middle[:, None, :], axis)
        seated = middle[:, None, :] + along[:, :, None] * axis[:, None, :]
        moved_points = turn(seated - pivot[:, None, :]) + pivot[:, None, :]
        moved_normals = turn(normals[rows])
        tangents = np.einsum('bij,bj->bi', back, rotations[rows, :, 0])
        com = np.einsum('bij,bj->bi', back,
                        np.asarray(context.center_of_mass)[None, :] - pivot) + pivot
        friction = gripper.friction_coefficient * factors[rows]
        forces = weight.contact_grip_forces(moved_points, moved_normals, e_n[rows], tangents,
                                            context, gripper, params, friction=friction,
                                            center_of_mass=com, deadline=deadline)
        ok[rows] = forces <= gripper.grip_force
    return ok.reshape(b, s)
