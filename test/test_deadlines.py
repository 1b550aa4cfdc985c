"""Deadlines inside the stages: a budget is honoured within 10 % + 50 ms whatever the mesh."""

import dataclasses
import gc
import math
import threading
import time

import numpy as np
import pytest
from quadgrasp_core.decomposition import decompose
from quadgrasp_core.decomposition.clustering import greedy_clustering
from quadgrasp_core.decomposition.meshes import clean_mesh
from quadgrasp_core.decomposition.moments import clean_face_moments
from quadgrasp_core.errors import check_deadline, Deadline, deadline_end, deadline_scope
from quadgrasp_core.errors import in_batches, PlanningTimeout
from quadgrasp_core.geometry import collision
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping import planner
from quadgrasp_core.grasping.candidates import evaluate
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.selection import robustness, weight
from quadgrasp_core.gripper import DEFAULT_GRIPPER, load_gripper
from quadgrasp_core.mechanics.contact.mesh import MeshContact
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import Scene
from quadgrasp_core.serving.parameters import parameter_specs, settings_from_values
from quadgrasp_core.serving.requests import Outcome, PlanRequest
from quadgrasp_core.serving.service import GraspService
from quadgrasp_core.warmup import freeze_heap
from quadgrasp_ros import cli
from quadgrasp_ros.cli_batch_inputs import collect_inputs
from quadgrasp_ros.cli_batch_job import run_job
from quadgrasp_ros.cli_io import Watchdog
from timing import served_heap

# A request's budget may be overrun by this fraction plus SLACK seconds (issue 13).
OVERRUN = 0.10
SLACK = 0.05


def _soup(n_faces, seed=7):
    """Return the issue's random triangle soup (every face its own triangle)."""
    rng = np.random.default_rng(seed)
    vertices = rng.normal(size=(30000, 3)) * 0.05
    faces = np.arange(30000).reshape(-1, 3)
    return vertices[:3 * n_faces], faces[:n_faces]


@pytest.fixture(scope='module')
def soup_object():
    """Return the prepared 10k-face soup of the issue's reproducer."""
    return GraspableObject.from_mesh(*_soup(10000))


@pytest.fixture(scope='module')
def small_soup_object():
    """
    Return a 3k-face soup: its postures take about 0.4 s, its pad closing 0.3-5 s.

    (The planner generates the postures of all regions before its first deadline check: 1.5 s
    on the 10k-face soup; the planner.py change of issue 13 checks inside that loop.)
    """
    return GraspableObject.from_mesh(*_soup(3000))


@pytest.fixture(scope='module')
def gripper():
    """Return the default gripper."""
    return load_gripper(DEFAULT_GRIPPER)


def _within(budget, elapsed):
    """Return True when ``elapsed`` seconds honour a ``budget`` of seconds."""
    return elapsed <= budget * (1.0 + OVERRUN) + SLACK


@pytest.fixture(autouse=True)
def _served_heap():
    """Time every test of this module in a frozen heap, as the node serves (``timing``)."""
    with served_heap():
        yield


def test_soup_plan_under_a_request_deadline_stops_in_time(small_soup_object, gripper):
    # The service's way: the request's deadline is ambient around the planner call, and the
    # stage in flight (the pad closing or the checks of the candidates) stops at it.
    start = time.perf_counter()
    with pytest.raises(PlanningTimeout, match='budget'):
        with deadline_scope(Deadline(start + 0.6, budget=0.6)):
            planner.plan_grasps(small_soup_object, gripper, timeout=0.6)
    assert _within(0.6, time.perf_counter() - start)


def test_soup_plan_with_timeout_stops_in_time(soup_object, gripper):
    start = time.perf_counter()
    with pytest.raises(PlanningTimeout):
        planner.plan_grasps(soup_object, gripper, timeout=1.0)
    assert _within(1.0, time.perf_counter() - start)


def test_ray_casts_stop_at_the_deadline_and_batching_changes_nothing():
    scene = RayScene(*_soup(10000))
    rng = np.random.default_rng(1)
    origins = rng.normal(size=(400000, 3))
    origins *= 1.0 / np.linalg.norm(origins, axis=1)[:, None]
    directions = -origins
    start = time.perf_counter()
    with pytest.raises(PlanningTimeout, match='pads'):
        scene.first_hits(origins, directions, deadline=start + 0.2,
                         stage='closing the pads on the mesh')
    assert _within(0.2, time.perf_counter() - start)
    few = slice(0, 5000)
    whole = scene.first_hits(origins[few], directions[few])
    batched = scene.first_hits(origins[few], directions[few], deadline=time.perf_counter() + 60)
    assert np.array_equal(whole[0], batched[0]) and np.array_equal(whole[1], batched[1])
    plain = scene.surface_distances(origins[few], directions[few])
    timed = scene.surface_distances(origins[few], directions[few],
                                    deadline=time.perf_counter() + 60)
    assert np.array_equal(plain, timed)


def test_skip_unusable_pad_closing_gives_the_same_plan(gripper):
    original = collision.ObjectGeometry.close_pads
    objects = [GraspableObject.from_mesh(*mesh) for mesh in (
        shapes.box(), shapes.can(), shapes.bottle(), shapes.mug(), _soup(1500))]
    for graspable in objects:
        plans = []
        for skip in (False, True):
            def close(self, *args, skip=skip, **kwargs):
                kwargs['skip_unusable'] = skip
                return original(self, *args, **kwargs)
            collision.ObjectGeometry.close_pads = close
            try:
                plans.append(evaluate.evaluate_candidates(Scene.of(graspable), gripper))
            finally:
                collision.ObjectGeometry.close_pads = original
        full, skipped = plans
        assert full.counts == skipped.counts
        assert full.verdicts == skipped.verdicts
        assert [(g.surface_id, g.candidate_index, g.quality) for g in full.candidates] == [
            (g.surface_id, g.candidate_index, g.quality) for g in skipped.candidates]


def test_decomposition_with_a_deadline_stops_in_time():
    vertices, faces = shapes.sphere(subdivisions=6)  # 81920 faces, about 0.7 s
    decompose(*shapes.sphere(subdivisions=1))  # numba kernels loaded
    for budget in (0.05, 0.3):
        start = time.perf_counter()
        with pytest.raises(PlanningTimeout):
            decompose(vertices, faces, deadline=start + budget)
        assert _within(budget, time.perf_counter() - start)


def test_clustering_loop_checks_the_deadline():
    mesh = clean_mesh(*shapes.sphere(subdivisions=6))
    origin = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    moments = clean_face_moments(mesh, origin, mesh.scale)
    # no deadline: the same tree as ever
    tree = greedy_clustering(moments[:2000], mesh.face_adjacency[:0], 0.016)
    assert tree.n_merges == 0
    # Timed after a small sphere's clustering (the compiled kernels load on their first use
    # in a process, 0.05-0.1 s) and a collection (a full one over the suite's objects can
    # take longer than the budget): the loop's own checks are what is measured.
    small = clean_mesh(*shapes.sphere(subdivisions=2))
    greedy_clustering(clean_face_moments(small, origin, small.scale), small.face_adjacency,
                      0.016)
    gc.collect()
    start = time.perf_counter()
    with pytest.raises(PlanningTimeout, match='clustering'):
        greedy_clustering(moments, mesh.face_adjacency, 0.016, deadline=start + 0.05)
    assert _within(0.05, time.perf_counter() - start)


def test_mesh_contact_stops_at_the_deadline():
    vertices, faces = shapes.sphere(radius=0.04, subdivisions=5)
    contact = MeshContact(RayScene(vertices, faces))
    k = 4000
    centres = np.tile([[0.0, -0.04, 0.0]], (k, 1))
    normals = np.tile([[0.0, 1.0, 0.0]], (k, 1))
    xs = np.tile([[1.0, 0.0, 0.0]], (k, 1))
    start = time.perf_counter()
    with pytest.raises(PlanningTimeout, match='contact'):
        contact.patches(centres, normals, xs, (0.02, 0.03), 0.002, 1e6, resolution=(48, 48),
                        deadline=start + 0.1)
    assert _within(0.1, time.perf_counter() - start)
    few = contact.patches(centres[:3], normals[:3], xs[:3], (0.02, 0.03), 0.002, 1e6)
    timed = contact.patches(centres[:3], normals[:3], xs[:3], (0.02, 0.03), 0.002, 1e6,
                            deadline=time.perf_counter() + 60)
    assert [p.area for p in few] == [p.area for p in timed]


def test_cancelled_deadline_and_ambient_scope():
    cancelled = threading.Event()
    deadline = Deadline(time.perf_counter() + 60, cancelled, 60)
    check_deadline(deadline, 'nothing')
    cancelled.set()
    with pytest.raises(PlanningTimeout, match='gave up'):
        check_deadline(deadline, 'nothing')
    # the ambient deadline is checked even when the work has a deadline of its own
    with deadline_scope(deadline):
        with pytest.raises(PlanningTimeout, match='gave up'):
            check_deadline(time.perf_counter() + 60, 'nothing')
        assert deadline_end(None) == deadline.end
    assert deadline_end(None) == float('inf')
    check_deadline(None, 'nothing')
    with pytest.raises(PlanningTimeout):
        check_deadline(time.perf_counter() - 1.0, 'nothing')


def _elapsed_at_best(function, repeats=3):
    """Return the shortest of ``repeats`` runs of ``function`` (PlanningTimeout expected), s."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        try:
            function()
        except PlanningTimeout:
            pass
        best = min(best, time.perf_counter() - start)
    return best


@pytest.fixture(scope='module')
def fuzz_sphere(gripper):
    """Return the fuzz bench's small sphere, planned once (ray scene and collision built)."""
    graspable = GraspableObject.from_mesh(*shapes.sphere(radius=0.03, subdivisions=2))
    planner.plan_grasps(graspable, gripper)
    return graspable


@pytest.mark.parametrize('kwargs, budget', [
    # 4 grasps x 10000 samples in one robustness batch: the pad closing of 40000 poses built
    # its arrays unchecked (+241 ms on a 0.1 s budget before the postures were batched)
    ({'metric': 'robust', 'robust_samples': 10000}, 0.1),
    # 4 x 200 samples: the minimum grip forces of 800 samples in one call (+238-369 ms on
    # 0.3 s before the weight stage was batched)
    ({'robust_candidates': 1000, 'robust_samples': 200}, 0.3),
])
def test_heavy_robustness_parameters_stop_in_time(fuzz_sphere, gripper, kwargs, budget):
    params = PlanParams(**kwargs)
    elapsed = _elapsed_at_best(
        lambda: planner.plan_grasps(fuzz_sphere, gripper, params, timeout=budget))
    assert _within(budget, elapsed), elapsed


def test_weight_stage_checks_the_deadline_between_batches(fuzz_sphere, gripper):
    plan = planner.plan_grasps(fuzz_sphere, gripper)
    plan_params = PlanParams()
    context = weight.weight_context(fuzz_sphere, plan_params)
    points, normals, e_n, tangents = weight.contact_arrays(plan.candidates[:1], 'stress')
    many = 200000  # seconds of closed-form solutions
    arrays = [np.repeat(a, many, axis=0) for a in (points, normals, e_n, tangents)]
    start = time.perf_counter()
    with pytest.raises(PlanningTimeout, match='weight'):
        weight.contact_grip_forces(*arrays, context, gripper, plan_params,
                                   deadline=start + 0.05)
    assert _within(0.05, time.perf_counter() - start)
    few = [a[:70] for a in arrays]
    plain = weight.contact_grip_forces(*few, context, gripper, plan_params)
    batched = weight.contact_grip_forces(*few, context, gripper, plan_params,
                                         deadline=time.perf_counter() + 60)
    assert np.array_equal(plain, batched)


def test_in_batches_sizes_batches_by_time_and_covers_everything():
    seen = []

    def slow(lo, hi):  # 1 ms per item
        seen.append((lo, hi))
        time.sleep(0.001 * (hi - lo))
    start = time.perf_counter()
    with pytest.raises(PlanningTimeout, match='sleeping'):
        in_batches(10000, start + 0.05, 'sleeping', slow, first=4)
    assert _within(0.05, time.perf_counter() - start)
    assert max(hi - lo for lo, hi in seen) <= 20  # about BATCH_SECONDS each, not thousands
    covered = []
    in_batches(1000, time.perf_counter() + 60, 'nothing',
               lambda lo, hi: covered.extend(range(lo, hi)), first=7)
    assert covered == list(range(1000))
    plain = []
    in_batches(10, None, 'nothing', lambda lo, hi: plain.append((lo, hi)), first=1, plain=4)
    assert plain == [(0, 4), (4, 8), (8, 10)]


def test_freeze_heap_takes_the_objects_of_start_up_out_of_collections():
    # The collector no longer sees an object alive at the freeze (gc.get_objects walks the
    # generations a collection walks, not the frozen one). The freeze count itself is not
    # compared: threads of earlier tests may free frozen objects at any time.
    marker = ['alive at start-up']
    try:
        frozen = freeze_heap()
        assert frozen > 10000
        assert all(obj is not marker for obj in gc.get_objects())
    finally:
        gc.unfreeze()
    assert any(obj is marker for obj in gc.get_objects())


def test_robustness_of_many_samples_stops_in_time(fuzz_sphere, gripper, monkeypatch):
    # One batch of 8 grasps x 10000 samples: the pad closing built the arrays of all 80000
    # poses before its first check (+110-250 ms on a 0.02 s budget); now in batches of time.
    monkeypatch.setattr(robustness, 'BATCH_GRASPS', 8)
    plan = planner.plan_grasps(fuzz_sphere, gripper)
    grasps = (plan.grasps * 8)[:8]
    params = PlanParams(robust_samples=10000)
    context = weight.weight_context(fuzz_sphere, params)
    budget = 0.02
    elapsed = _elapsed_at_best(lambda: robustness.robustness(
        grasps, Scene.of(fuzz_sphere), gripper, params, context,
        deadline=time.perf_counter() + budget))
    assert _within(budget, elapsed), elapsed


# ---- budgets of whole commands and requests (issue 22): reading and decomposition included ----
#
# The contract is on the command's own elapsed time (cli.main, run_job, GraspService.plan)
# against its budget, never on how fast the machine is. Margins under load (2 shared cores):
# the work checks its deadline every few ms and stops by itself; when a step cannot check it,
# the watchdog gives up a quarter of the allowance (0.1 T + 0.05) after the deadline and looks
# every 10 ms, so with T = 2 s the answer is due by 2.08 s and has 0.17 s to spare before
# 2.25 s, dozens of scheduler time slices even with four runnable processes per core.

COMMAND_BUDGET = 2.0


def _write_ply(path, vertices, faces):
    """Write a binary little-endian PLY of float64 vertices (independent of trimesh)."""
    header = (f'ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n'
              'property double x\nproperty double y\nproperty double z\n'
              f'element face {len(faces)}\nproperty list uchar int vertex_indices\n'
              'end_header\n')
    records = np.zeros(len(faces), dtype=[('n', 'u1'), ('i', '<i4', (3,))])
    records['n'] = 3
    records['i'] = faces
    with open(path, 'wb') as stream:
        stream.write(header.encode('ascii'))
        stream.write(np.ascontiguousarray(vertices, dtype='<f8').tobytes())
        stream.write(records.tobytes())
    return str(path)


def _shuffled_soup(vertices, faces, seed=5):
    """Return a mesh as a triangle soup: every face its own three vertices, faces shuffled."""
    order = np.random.default_rng(seed).permutation(len(faces))
    corners = np.asarray(vertices)[np.asarray(faces)[order]].reshape(-1, 3)
    return corners, np.arange(len(corners), dtype=np.int64).reshape(-1, 3)


@pytest.fixture(scope='module')
def soup_files(tmp_path_factory):
    """Return the PLY files of the random 10k-face soup and of a shuffled 82k-face sphere."""
    directory = tmp_path_factory.mktemp('soups')
    return {'random': _write_ply(directory / 'soup.ply', *_soup(10000)),
            'sphere': _write_ply(directory / 'sphere_soup.ply',
                                 *_shuffled_soup(*shapes.sphere(0.03, subdivisions=6)))}


@pytest.mark.parametrize('soup', ['random', 'sphere'])
def test_plan_command_budget_covers_reading_and_decomposition(soup_files, soup, tmp_path,
                                                              capsys):
    # Before issue 22 the budget started after the decomposition: `plan soup.ply --timeout 3`
    # answered after 7.7 s. The random soup is about 4 budgets of work on the 2-core machine
    # (decomposition 4.7 s alone), so it must time out; the sphere soup (welded back into a
    # sphere at intake) may finish in time on a fast machine: either way within the budget.
    out = tmp_path / 'plan.json'
    start = time.perf_counter()
    code = cli.main(['plan', soup_files[soup], '--timeout', str(COMMAND_BUDGET),
                     '--json', str(out), '--no-progress'])
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err
    assert _within(COMMAND_BUDGET, elapsed), (elapsed, err)
    if soup == 'random' or code not in (cli.EXIT_OK, cli.EXIT_NO_GRASP):
        assert code == cli.EXIT_ERROR, err
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and 'timed out after' in lines[0], err
        assert 'raise --timeout' in lines[0] and 'reading, decomposition' in lines[0], err
        assert not out.exists()


def test_batch_job_budget_covers_reading_and_decomposition(soup_files, gripper):
    item = collect_inputs([soup_files['random']], [])[0]
    job = {'item': item, 'scale': 1.0, 'base': PlanParams(), 'lowest': False,
           'timeout': COMMAND_BUDGET, 'options': {}, 'version': 'test', 'failure_key': 'k',
           'grippers': [(gripper, 'g')]}
    start = time.perf_counter()
    records = run_job(job)
    assert _within(COMMAND_BUDGET, time.perf_counter() - start)
    assert [r['kind'] for r in records] == ['failure']
    assert records[0]['error'].startswith('timed out')


def test_watchdog_gives_up_on_a_step_that_never_checks():
    watchdog = Watchdog()
    budget = 0.3
    start = time.perf_counter()
    watchdog.deadline(budget, start, 'sleeping')
    with pytest.raises(PlanningTimeout, match='did not stop in time'):
        watchdog.run(lambda: time.sleep(3.0))  # a step without a deadline check
    assert _within(budget, time.perf_counter() - start)
    assert watchdog.cancelled.is_set()  # the abandoned work stops at its next check
    with pytest.raises(PlanningTimeout, match='gave up'):
        watchdog.current.check('the next step')
    # no deadline: wait for the work, hand back its value and its errors
    calm = Watchdog()
    assert calm.run(lambda: 42) == 42
    with pytest.raises(KeyError):
        calm.run(lambda: {}['missing'])
    assert not calm.cancelled.is_set()


def test_service_budget_counts_from_the_receipt_of_the_request():
    settings = settings_from_values({spec.name: spec.default for spec in parameter_specs()})
    service = GraspService()
    try:
        vertices, faces = shapes.box()
        request = PlanRequest(vertices=vertices, faces=faces, n_faces=len(faces),
                              n_vertices=len(vertices), timeout=1.0)
        # received 5 s ago with a 1 s budget: nothing is left, whatever the work would take
        late = dataclasses.replace(request, received=time.monotonic() - 5.0)
        start = time.perf_counter()
        outcome = service.plan(late, settings)
        assert outcome.code == Outcome.TIMED_OUT, outcome.message
        assert time.perf_counter() - start < 1.0
        # received now (and None, meaning now): the box plans within its budget
        for received in (time.monotonic(), None):
            fresh = dataclasses.replace(request, timeout=60.0, received=received)
            assert service.plan(fresh, settings).code == Outcome.SUCCESS
    finally:
        service.shutdown()
