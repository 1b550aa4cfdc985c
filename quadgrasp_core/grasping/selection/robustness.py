"""
Robust quality: the fraction of perturbed executions under which a grasp still holds.

``robustness`` draws ``params.robust_samples`` perturbations per grasp
(``sample_perturbations``: a grasp-centre offset, a rotation about it and a friction factor,
seeded per grasp). A sample passes when its pose evaluation passes (``poses.evaluate_poses``:
pads closed from the nominal pre-grasp opening around the perturbed pose, ``pregrasp_reaches``;
opening, collision, mesh patches at ``SAMPLE_MESH_RESOLUTION``; no target-region, curvature or
approach checks), no gripper part meets the scene's obstacles (``Scene.collision_geometries``,
checked as ``ranking`` checks the nominal pose: a sample pushed into an obstacle fails) and its
re-seated contacts hold the weight at the checked force (``weight.check_force``:
``gripper.grip_force`` unless the planner chooses the force) by ``weight.contact_grip_forces``
(rim grasps scaled by ``weight.tilt_factors``). ``sample_outcomes`` gives each sample's minimum
grip force (inf for a sample that fails a pose or obstacle check), from which the robustness,
the robust metrics and the recommended grip force are taken, and its squeeze margin
(``squeeze.squeeze_margins``, for ``robust_squeeze_margin``). The model, the re-seating and the
cost: docs/holding.md ("Robustness"), docs/grasp_quality.md ("The squeeze in the robust
quality").
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core.errors import ParameterError, PlanningTimeout
from quadgrasp_core.grasping.approach import poses_meet, standoff_of
from quadgrasp_core.grasping.candidates.poses import evaluate_poses, PoseFlags, PoseOptions
from quadgrasp_core.grasping.candidates.squeeze import line_margins, squeeze_margins
from quadgrasp_core.grasping.selection import weight
from quadgrasp_core.scene import Scene
from scipy.spatial.transform import Rotation

#: Samples whose obstacle boxes are checked in one call (the deadline is checked between them;
#: 64 rather than 16: a third less time in the samples' obstacle check, the same verdicts).
CHECK_EVERY = 64
#: Grasps whose samples are evaluated in one batch (the deadline is checked between batches;
#: 16 rather than 4: a tenth less time on the cloud scenes' leading grasps, the same forces).
BATCH_GRASPS = 16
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
    ``params.robust_samples``. Offsets and rotation vectors are drawn in the grasp's own frame
    (its x, y, z axes) and returned in the mesh frame, so a grasp's samples turn with the
    object (the same values whatever the mesh's frame); the rotations are about the grasp
    centre, the factors multiply the friction coefficient.
    """
    s = params.robust_samples
    rng = np.random.default_rng(np.random.SeedSequence(
        [int(params.seed), int(grasp.surface_id), int(grasp.candidate_index)]))
    axes = np.asarray(grasp.rotation, dtype=np.float64)
    offsets = (rng.normal(0.0, 1.0, (s, 3)) * params.position_sigma) @ axes.T
    turns = (rng.normal(0.0, 1.0, (s, 3)) * params.angle_sigma) @ axes.T
    factors = np.maximum(1.0 + params.friction_sigma * rng.normal(0.0, 1.0, s),
                         MIN_FRICTION_FACTOR)
    return offsets, Rotation.from_rotvec(turns).as_matrix(), factors


def pregrasp_reaches(grasps, gripper):
    """
    Return (k,) float64 metres: where each grasp's pads start closing, from its centre.

    Half the pre-grasp opening, ``opening_width + 2 pregrasp_clearance`` at most
    ``max_opening``: the robot opens the gripper that wide for the nominal grasp and closes it
    wherever the perturbed pose puts it. Closing from outside the whole mesh instead met the far
    side of a ring's tube or a mug's wall first (a torus's grasps lost 13 to 16 of their 16
    samples as too wide; all of them held in the physics check).
    """
    widths = np.array([g.opening_width for g in grasps], dtype=np.float64)
    return 0.5 * np.minimum(widths + 2.0 * gripper.pregrasp_clearance, gripper.max_opening)


def robustness(grasps, scene, gripper, params, context, deadline=math.inf):
    """
    Return (k,) float64 in [0, 1]: the fraction of perturbed samples under which each grasp holds.

    The fraction of ``sample_grip_forces`` at most ``weight.check_force(gripper, params)``;
    the parameters are those of ``sample_grip_forces``.
    """
    forces = sample_grip_forces(grasps, scene, gripper, params, context, deadline)
    return surviving_fraction(forces, weight.check_force(gripper, params))


def surviving_fraction(forces, grip_force):
    """Return (k,) float64: the fraction of each row of ``forces`` (k, s) N <= ``grip_force``."""
    forces = np.asarray(forces, dtype=np.float64)
    return (forces <= grip_force).mean(axis=1)


def sample_grip_forces(grasps, scene, gripper, params, context, deadline=math.inf):
    """
    Return (k, s) float64 newtons: each perturbed sample's minimum grip force per grasp.

    ``sample_outcomes``' forces alone (the squeeze is not evaluated); arguments as there.
    """
    return sample_outcomes(grasps, scene, gripper, params, context, deadline,
                           squeeze=False).forces


@dataclasses.dataclass(frozen=True, eq=False)
class SampleOutcomes:
    """
    What the robustness samples of k grasps give (s samples each, ``sample_perturbations``).

    Attributes
    ----------
    forces : (k, s) float64, newtons
        The coupled-finger minimum grip force over the gravity cone of every sample; inf for
        a sample that fails its pose or obstacle check or that no force up to
        ``max_grip_force`` holds.
    squeeze : (k, s) float64 or None
        Each sample's squeeze margin (``squeeze.squeeze_margins`` at the sample's closed pads
        and friction where a first touch leaves its friction cone, at most the grasp's own
        ``squeeze.line_margins`` with the sample's friction; inf where neither spends friction
        or the sample fails its pose check); None: not evaluated.

    """

    forces: np.ndarray
    squeeze: object = None


def sample_outcomes(grasps, scene, gripper, params, context, deadline=math.inf, squeeze=True):
    """
    Return the ``SampleOutcomes`` of the perturbed samples of grasps.

    Parameters
    ----------
    grasps : sequence of results.Grasp
        The grasps to score (mesh frame; their ``position`` is the grasp centre at touch).
    scene : scene.Scene
        The scene they were planned in: its target (``geometry``, ``mesh_contact``) and the
        geometry no gripper part may meet (``collision_geometries``).
    gripper : gripper.Gripper
        The gripper (stroke, pads, collision boxes, ``max_grip_force``, friction).
    params : params.PlanParams
        ``robust_samples`` (``s``), ``position_sigma``, ``angle_sigma``, ``friction_sigma``,
        ``seed``, ``e_n_model`` and ``friction_edges``.
    context : weight.WeightContext
        The load (mass, centre of mass, gravity cone).
    deadline : float
        ``time.perf_counter()`` value after which ``PlanningTimeout`` is raised (checked
        between batches and stages).
    squeeze : bool
        Also evaluate each sample's squeeze margin (``SampleOutcomes.squeeze``).

    Returns
    -------
    SampleOutcomes
        Per grasp and sample (``sample_perturbations`` order; see the module docstring).

    """
    if not isinstance(scene, Scene):
        raise ParameterError(f'scene must be a scene.Scene, got {type(scene).__name__}')
    grasps = list(grasps)
    forces = np.full((len(grasps), params.robust_samples), np.inf)
    margins = np.full(forces.shape, np.inf) if squeeze else None
    for start in range(0, len(grasps), BATCH_GRASPS):
        _check(deadline)
        batch = grasps[start:start + BATCH_GRASPS]
        part = slice(start, start + len(batch))
        forces[part], squeezed = _sample_forces(batch, scene, gripper, params, context,
                                                deadline, squeeze)
        if squeeze:
            margins[part] = squeezed
    return SampleOutcomes(forces=forces, squeeze=margins)


def _check(deadline):
    if time.perf_counter() > deadline:
        raise PlanningTimeout('planning ran out of its budget while estimating the robustness '
                              'of the leading grasps; give a longer timeout or fewer '
                              'robust_candidates / robust_samples')


def _sample_forces(batch, scene, gripper, params, context, deadline, squeeze):
    """
    Return the samples' minimum grip forces of a batch ((b, s) float64 N, inf: fails).

    And their squeeze margins ((b, s) float64, inf: none to spend), None unless ``squeeze``.
    """
    graspable = scene.graspable
    s = params.robust_samples
    b = len(batch)
    offsets, turns, factors = zip(*(sample_perturbations(g, params) for g in batch))
    offsets = np.concatenate(offsets)
    turns = np.concatenate(turns)
    factors = np.concatenate(factors)
    grasp_positions = np.array([g.position for g in batch], dtype=np.float64)
    grasp_rotations = np.array([g.rotation for g in batch], dtype=np.float64)
    rotations = turns @ np.repeat(grasp_rotations, s, axis=0)
    positions = np.repeat(grasp_positions, s, axis=0) + offsets
    # Re-close the pads from the perturbed poses, the pose checks the samples share with the
    # planner (no target or approach checks) and the mesh patches of both pads. The pads close
    # from the open gripper of the pre-grasp (``pregrasp_reaches``), as the robot closes them.
    flags = dataclasses.replace(PoseFlags.free(len(positions)),
                                closing_reach=np.repeat(pregrasp_reaches(batch, gripper), s))
    evaluated = evaluate_poses(graspable, gripper, positions, rotations, flags=flags,
                               options=PoseOptions(resolution=SAMPLE_MESH_RESOLUTION,
                                                   patch_objects=False,
                                                   e_n_model=params.e_n_model, stroke=False,
                                                   contact_force=params.contact_force(gripper)),
                               deadline=deadline)
    _check(deadline)
    contacts = evaluated.contacts
    ok = evaluated.passed
    # The scene's obstacles at the sample's pose, for the samples still passing (the grasp-pose
    # half of the selection's obstacle check).
    obstacles = scene.collision_geometries()
    if obstacles:
        standoff = standoff_of(gripper, params)
        closed = evaluated.closed
        passing = np.flatnonzero(ok)
        for lo in range(0, len(passing), CHECK_EVERY):
            _check(deadline)
            rows = passing[lo:lo + CHECK_EVERY]
            ok[rows[poses_meet(obstacles, gripper, closed.position[rows], rotations[rows],
                               closed.width[rows], standoff)]] = False
        _check(deadline)
    squeezed = None
    if squeeze:
        # The squeeze at the sample's closed pads, with the sample's friction.
        squeezed = np.full(len(ok), np.inf)
        passing = np.flatnonzero(ok)
        closed = evaluated.closed
        squeezed[passing] = squeeze_margins(
            graspable.geometry.scene, gripper, closed.position[passing], rotations[passing],
            closed.width[passing], closed.touch_face[passing],
            gripper.friction_coefficient * factors[passing])
        # Where the first touches stay in their cones, a sample's line is the nominal one
        # turned by the pads' tilt, which the object follows (the re-seating): the nominal
        # pose's own line margin, with the sample's friction, bounds every sample.
        nominal = line_margins(graspable.geometry.scene, gripper, grasp_positions,
                               grasp_rotations,
                               np.array([g.opening_width for g in batch], dtype=np.float64),
                               gripper.friction_coefficient)
        squeezed = np.minimum(squeezed.reshape(b, s), nominal[:, None] * factors.reshape(b, s))
        _check(deadline)
    held = contacts.usable & ok[contacts.rows]
    out = np.full(len(ok), np.inf)
    points, normals, e_n = contacts.centroid[held], contacts.normal[held], contacts.e_n[held]

    # The least force that holds the weight, with the sample's friction. The problem is turned
    # by the inverse of the sample's rotation about its grasp centre, so that gravity (fixed
    # relative to the gripper) keeps its nominal directions.
    rows = contacts.rows[held]
    if len(rows):
        back = np.transpose(turns[rows], (0, 2, 1))
        pivot = positions[rows]

        def turn(vectors):
            return np.einsum('bij,bkj->bki', back, vectors)

        # Re-seating (docs/holding.md, "Robustness"): the centroids moved onto their common
        # normal line through their midpoint.
        middle = points.mean(axis=1)
        axis = normals[:, 0]
        along = np.einsum('bkj,bj->bk', points - middle[:, None, :], axis)
        seated = middle[:, None, :] + along[:, :, None] * axis[:, None, :]
        moved_points = turn(seated - pivot[:, None, :]) + pivot[:, None, :]
        moved_normals = turn(normals)
        tangents = np.einsum('bij,bj->bi', back, rotations[rows, :, 0])
        com = np.einsum('bij,bj->bi', back,
                        np.asarray(context.center_of_mass)[None, :] - pivot) + pivot
        friction = gripper.friction_coefficient * factors[rows]
        forces = weight.contact_grip_forces(moved_points, moved_normals, e_n, tangents,
                                            context, gripper, params, friction=friction,
                                            center_of_mass=com, deadline=deadline)
        out[rows] = forces
    # Rim grasps' pads also resist tilting: their samples' point-contact forces scaled by the
    # nominal grasp's ratio of the two models (``weight.tilt_factors``).
    out = out.reshape(b, s) * weight.tilt_factors(batch, context, gripper, params)[:, None]
    return out, squeezed
