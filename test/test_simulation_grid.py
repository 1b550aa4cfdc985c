"""Tests of the grid pad of the physics check (Protocol.pad_model='grid') against closed forms."""

import dataclasses
import json
import math

import numpy as np
import pytest
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.simulation import GraspSimulator
from quadgrasp_core.simulation import Protocol
from quadgrasp_core.simulation import protocol as protocol_module
from quadgrasp_core.simulation.model import import_mujoco
from scipy.optimize import brentq
from test_simulation import write_cube_plan
import trimesh

try:  # through the package, so that MUJOCO_GL=egl is chosen before MuJoCo loads
    import_mujoco()
except ImportError:
    pytest.skip('mujoco is not installed', allow_module_level=True)

G = 9.81
# Approach from above (gripper z = world -z), closing along world +y, gripper x = world -x.
TOP_DOWN = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
GRID = (5, 7)
# As test_simulation.QUIET (a slow 20 mm lift, peak acceleration 1 % of g, no shaking, no
# noise), with grid pads.
QUIET = Protocol(lift_height=0.02, lift_time=1.0, hold_time=0.5, shake_cycles=0,
                 position_noise=0.0, angle_noise=0.0, pad_model='grid', pad_grid=GRID)


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85')


def cell_centres(gripper, grid):
    """Return the (n, 2) (x, z) centres of grid equal cells of the pad rectangle, metres."""
    xs = [(-0.5 + (i + 0.5) / grid[0]) * gripper.pad_width for i in range(grid[0])]
    zs = [(-0.5 + (j + 0.5) / grid[1]) * gripper.pad_length for j in range(grid[1])]
    return np.array([(x, z) for z in zs for x in xs])


def bisect(simulator, low, high, halvings, position, width, friction, protocol):
    """Return the least grip force (N) that holds, by bisection between low and high."""
    def holds(force):
        return simulator.simulate(position, TOP_DOWN, width, grip_force=force,
                                  friction=friction, protocol=protocol).trials[0].success
    assert not holds(low) and holds(high)
    for _ in range(halvings):
        middle = 0.5 * (low + high)
        if holds(middle):
            high = middle
        else:
            low = middle
    return 0.5 * (low + high)


def test_grid_points_sit_on_the_pad_face_at_the_cell_centres(gripper):
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    simulator = GraspSimulator(cube.vertices, cube.faces, gripper, mass=0.2, protocol=QUIET,
                               cache_dir=False, visual=False)
    sim = simulator.sim
    expected = cell_centres(gripper, GRID)
    for side, geoms in zip((-1.0, 1.0), sim.pad_geoms):
        assert len(geoms) == GRID[0] * GRID[1]
        positions = sim.model.geom_pos[geoms]
        radii = sim.model.geom_size[geoms, 0]
        np.testing.assert_allclose(positions[:, [0, 2]], expected, atol=1e-12)
        # The apex of each sphere (towards the object, -side along y) is the pad face y = 0.
        np.testing.assert_allclose(positions[:, 1] - side * radii, 0.0, atol=1e-12)
        assert np.all(sim.model.geom_condim[geoms] == 3)
        assert np.all(sim.model.geom_friction[geoms, 1:] == 0.0)


def test_grid_points_share_the_winkler_stiffness(gripper):
    # Pressed flat with F, every point penetrates F / K (K = pad_stiffness * pad area, the
    # whole pad's stiffness split evenly) and carries F / n.
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    simulator = GraspSimulator(cube.vertices, cube.faces, gripper, mass=0.2, protocol=QUIET,
                               cache_dir=False, visual=False)
    force = 20.0
    result = simulator.simulate((0, 0, 0), TOP_DOWN, 0.04, grip_force=force,
                                protocol=dataclasses.replace(QUIET, hold_time=0.1,
                                                             lift_height=0.01))
    assert result.success and result.pad_model == 'grid'
    assert math.isnan(result.torsional_length)
    stiffness = gripper.pad_stiffness * gripper.pad_width * gripper.pad_length
    assert result.pad_stiffness == pytest.approx(stiffness)
    mujoco, model, data = simulator.sim.mujoco, simulator.sim.model, simulator.sim.data
    count = GRID[0] * GRID[1]
    assert data.ncon == 2 * count
    depths = -np.array([data.contact.dist[i] for i in range(data.ncon)])
    np.testing.assert_allclose(depths, force / stiffness, rtol=0.05)
    normals = []
    for index in range(data.ncon):
        wrench = np.zeros(6)
        mujoco.mj_contactForce(model, data, index, wrench)
        normals.append(wrench[0])
    np.testing.assert_allclose(normals, force / count, rtol=0.05)


def test_grid_pad_box_slips_at_coulomb_limit(gripper):
    # Gravity along gripper x, perpendicular to the closing axis: two pads hold m g when
    # 2 mu F >= m g, whatever the distribution of the normal force over the points.
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    simulator = GraspSimulator(cube.vertices, cube.faces, gripper, mass=0.2, protocol=QUIET,
                               cache_dir=False, visual=False)
    mu = 0.5
    expected = 0.2 * G / (2.0 * mu)
    # 5 halvings of [0.5, 2] F*: resolution 1.5 / 64 = 2.3 % of F*; the lift adds 1 % of g.
    threshold = bisect(simulator, 0.5 * expected, 2.0 * expected, 5, (0.0, 0.0, 0.0), 0.04, mu,
                       dataclasses.replace(QUIET, gravity='-x'))
    assert threshold == pytest.approx(expected, rel=0.05)


def test_grid_pad_torsion_of_an_off_centre_rod_follows_its_own_e_n(gripper):
    # A 200 x 20 x 60 mm rod along world x (its side face covers the whole 22 x 35 mm pad),
    # grasped d = 50 mm from its centre; the weight's torque m g d acts about the closing axis.
    # The point forces' moments about the pad's in-plane axes cancel between the two pads, so
    # the pressure stays uniform: each of the n points presses F / n and can carry mu F / n in
    # any direction. For pure torsion that is mu F e_n with e_n the mean distance of the points
    # from the pad centre; the soft-finger ellipse (f_t / mu)^2 + (tau / (mu e_n))^2 <= F^2 then
    # gives the limit F* = m g / (2 mu) sqrt(1 + (d / e_n)^2) (f_t = m g / 2, tau = m g d / 2
    # per pad). The exact limit of the n Coulomb points (the support function of their
    # disc sum) differs from the ellipse by 0.4 % here (docs/simulation.md).
    rod = trimesh.creation.box((0.2, 0.02, 0.06))
    mass, mu, d = 0.1, 0.5, 0.05
    points = cell_centres(gripper, GRID)
    e_n = float(np.mean(np.hypot(points[:, 0], points[:, 1])))
    assert 0.010 < e_n < 0.012  # near the continuous rectangle's 11.08 mm
    limit = mass * G / (2.0 * mu) * math.sqrt(1.0 + (d / e_n) ** 2)
    simulator = GraspSimulator(rod.vertices, rod.faces, gripper, mass=mass, protocol=QUIET,
                               cache_dir=False, visual=False)
    # The onset of turning: a rod that turns more than 1 deg fails. (Under the default 10 deg
    # rule a rod just below F* turns a few degrees and then sticks: once it turns the normal
    # forces shift to the outer points, docs/simulation.md.) 5 halvings of [0.5, 2] F*:
    # resolution 2.3 %; the lift 1 %; tolerance 5 %.
    strict = dataclasses.replace(QUIET, slip_angle=math.radians(1.0))
    threshold = bisect(simulator, 0.5 * limit, 2.0 * limit, 5, (d, 0.0, 0.0), 0.02, mu, strict)
    assert threshold == pytest.approx(limit, rel=0.05)


def sphere_patch(gripper, grid, radius, force):
    """
    Return a grid pad's (sum of normal forces N, torsion per unit friction N m) on a sphere.

    The pad presses ``force`` N along the closing axis onto a sphere of ``radius`` m at its
    equator. The closed form of the grid's Winkler points: a point at (x, z) on the pad is a
    sphere of radius rho (half the soft layer) whose apex is on the pad face; with the face
    moved delta past the first touch, its centre lies at c = (x, R - delta + rho, z) from the
    sphere's centre and it presses k (R + rho - |c|) along c (k: its share of the pad
    stiffness). The friction of a point can act along the circle about the closing axis (tangent
    to the sphere), at the lever R sqrt(x^2 + z^2) / |c| of its contact point.
    """
    points = cell_centres(gripper, grid)
    k = gripper.pad_stiffness * gripper.pad_width * gripper.pad_length / len(points)
    rho = 0.5 * min(gripper.indentation_depth, 0.5 * gripper.finger_thickness)
    lateral = np.hypot(points[:, 0], points[:, 1])

    def state(delta):
        centre = np.hypot(lateral, radius - delta + rho)
        pressed = k * np.clip(radius + rho - centre, 0.0, None)
        return pressed, (radius - delta + rho) / centre, radius * lateral / centre

    delta = brentq(lambda t: float(np.sum(np.prod(state(t)[:2], axis=0))) - force, 0.0,
                   0.5 * radius)
    pressed, _, lever = state(delta)
    return float(pressed.sum()), float(np.sum(pressed * lever))


def test_grid_pad_torsion_on_a_sphere_follows_the_winkler_closed_form(gripper):
    # A 40 mm sphere grasped at its equator, its centre of mass d = 60 mm off the closing axis:
    # the weight's torque m g d about that axis is carried by the torsion of two small, curved
    # patches (about 5 mm across at 10 N), where soft friction turned the patch early
    # (docs/simulation.md). The limit force F* of the soft-finger ellipse per pad,
    # (m g / 2 / (mu N))^2 + (m g d / 2 / (mu T))^2 = 1 with N and T of ``sphere_patch`` at F*
    # (the force term is 0.3 % of it at d / e_n = 20, so the ellipse's approximation of the
    # points' exact limit hardly enters). The onset of turning by more than 1 deg, 5 halvings
    # of [0.5, 2] F* (2.3 %), the lift 1 %, tolerance 8 %: the points on the polyhedral sphere
    # and its tilted normals.
    grid, radius, mass, d, mu = (10, 15), 0.02, 0.05, 0.06, 0.5
    weight = mass * G

    def excess(force):
        total, torsion = sphere_patch(gripper, grid, radius, force)
        return ((0.5 * weight / (mu * total)) ** 2
                + (0.5 * weight * d / (mu * torsion)) ** 2 - 1.0)

    limit = brentq(excess, 0.5, 60.0)
    total, torsion = sphere_patch(gripper, grid, radius, limit)
    assert 0.002 < torsion / total < 0.004  # e_n of the patch: about 3 mm
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    protocol = dataclasses.replace(QUIET, pad_grid=grid, slip_angle=math.radians(1.0))
    simulator = GraspSimulator(sphere.vertices, sphere.faces, gripper, mass=mass,
                               center_of_mass=(d, 0.0, 0.0), protocol=protocol,
                               cache_dir=False, visual=False)
    threshold = bisect(simulator, 0.5 * limit, 2.0 * limit, 5, (0.0, 0.0, 0.0), 2.0 * radius,
                       mu, protocol)
    assert threshold == pytest.approx(limit, rel=0.08)


def test_grid_points_on_seams_of_convex_pieces_get_the_arena_they_need(gripper):
    # A 120 x 17 x 40 mm bar pressed flat over its side by 10 x 17 points a pad (the least
    # grid whose arena is above the 16 MiB floor), as one convex piece and as seven whose
    # seams run through six of the ten columns of points. A point on a seam touches two
    # pieces: more contacts than the arena sized for one a point holds. MuJoCo only warns and
    # steps on without some of them (checked: the bar is then pushed away as the pads close).
    # The simulator compiles the model again with arena for two contacts a point and runs the
    # trial again; the bar holds, as the one piece does.
    length, thick, tall = 0.12, 0.017, 0.04
    grid = (10, 17)
    columns = np.unique(np.round(cell_centres(gripper, grid)[:, 0], 12))
    cuts = [-0.5 * length] + [columns[i] for i in (1, 2, 4, 5, 7, 8)] + [0.5 * length]

    def piece(a, b):
        box = trimesh.creation.box((b - a, thick, tall))
        box.apply_translation((0.5 * (a + b), 0.0, 0.0))
        return np.asarray(box.vertices)

    whole = trimesh.creation.box((length, thick, tall))
    protocol = dataclasses.replace(QUIET, pad_grid=grid)
    outcomes = []
    for pieces in ([piece(cuts[0], cuts[-1])], [piece(a, b) for a, b in zip(cuts, cuts[1:])]):
        simulator = GraspSimulator(whole.vertices, whole.faces, gripper, mass=0.05,
                                   protocol=protocol, cache_dir=False, visual=False,
                                   pieces=pieces)
        trial = simulator.simulate((0.0, 0.0, 0.0), TOP_DOWN, thick).trials[0]
        outcomes.append((trial.success, simulator.sim.contacts_per_point))
    assert outcomes == [(True, 1), (True, 2)]


def test_a_trial_out_of_arena_is_run_again_with_more(gripper, monkeypatch):
    # MuJoCo raises FatalError when its noslip solver's dense matrices do not fit the arena
    # (seen on the built-in elliptic bottle at 10 x 15 points: 468 contacts, 1405 rows, where
    # 300 points were sized for). The first attempt fails so; the simulator compiles a model
    # with arena for two contacts a point and the trial runs again. Another FatalError is not
    # caught.
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    simulator = GraspSimulator(cube.vertices, cube.faces, gripper, mass=0.2, protocol=QUIET,
                               cache_dir=False, visual=False)
    mujoco = simulator.sim.mujoco
    real = protocol_module.run_trial
    calls = []

    def once_out_of_memory(sim, *args, **kwargs):
        calls.append(sim.contacts_per_point)
        if len(calls) == 1:
            raise mujoco.FatalError('mj_stackAlloc: out of memory, stack overflow')
        return real(sim, *args, **kwargs)

    monkeypatch.setattr(protocol_module, 'run_trial', once_out_of_memory)
    assert simulator.simulate((0.0, 0.0, 0.0), TOP_DOWN, 0.04).trials[0].success
    assert calls == [1, 2]

    def broken(sim, *args, **kwargs):
        raise mujoco.FatalError('mj_someOtherFailure')

    monkeypatch.setattr(protocol_module, 'run_trial', broken)
    with pytest.raises(mujoco.FatalError, match='mj_someOtherFailure'):
        simulator.simulate((0.0, 0.0, 0.0), TOP_DOWN, 0.04)


def test_simulator_takes_only_valid_convex_pieces(gripper):
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    for pieces in ([], [np.zeros((3, 3))], [np.zeros((8, 3))], [np.full((8, 3), np.nan)]):
        with pytest.raises(MeshError, match='convex piece|at least one'):
            GraspSimulator(cube.vertices, cube.faces, gripper, cache_dir=False, visual=False,
                           pieces=pieces)


def test_a_simulator_recompiles_for_another_pad_model(gripper):
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    simulator = GraspSimulator(cube.vertices, cube.faces, gripper, mass=0.2,
                               protocol=dataclasses.replace(QUIET, pad_model='ellipsoid'),
                               cache_dir=False, visual=False)
    assert [len(g) for g in simulator.sim.pad_geoms] == [1, 1]
    result = simulator.simulate((0, 0, 0), TOP_DOWN, 0.04, grip_force=10.0,
                                protocol=dataclasses.replace(QUIET, pad_grid=(3, 4)))
    assert result.pad_model == 'grid' and result.success
    assert [len(g) for g in simulator.sim.pad_geoms] == [12, 12]


def test_a_fine_grid_pressed_flat_on_a_face_fits_the_contact_solver(gripper):
    # A 40 mm cube held across two faces by 15 x 23 points a pad: all 690 points press at
    # once, 2070 constraint rows; MuJoCo's own arena guess (14 MiB) overflowed in the noslip
    # solver's dense matrices at 435 contacts (a can's side), the model now sizes it.
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    fine = dataclasses.replace(QUIET, pad_grid=(15, 23), lift_time=0.3, hold_time=0.1)
    simulator = GraspSimulator(cube.vertices, cube.faces, gripper, mass=0.1, protocol=fine,
                               cache_dir=False, visual=False)
    assert [len(g) for g in simulator.sim.pad_geoms] == [345, 345]
    # 0.1 kg holds at 10 N (mu 0.5 per pad: 10 N of friction against 0.98 N).
    assert simulator.simulate((0, 0, 0), TOP_DOWN, 0.04, grip_force=10.0).success


@pytest.mark.parametrize('changes', [{'pad_model': 'box'}, {'pad_grid': (0, 3)},
                                     {'pad_grid': (3,)}, {'pad_grid': (2.0, 3)},
                                     {'pad_grid': (21, 20)}])
def test_protocol_rejects_bad_pad_settings(changes):
    with pytest.raises(ParameterError):
        Protocol(**changes)


def test_cli_simulates_with_grid_pads(tmp_path, gripper):
    from quadgrasp_ros import cli
    mesh_path, plan_path = write_cube_plan(tmp_path, gripper)
    out = tmp_path / 'sim.json'
    status = cli.main(['simulate', str(mesh_path), '--grasps', str(plan_path), '--mass', '0.1',
                       '--pad-model', 'grid', '--json', str(out)])
    assert status == 0
    document = json.loads(out.read_text())
    assert document['params']['pad_model'] == 'grid'
    grasp = document['grasps'][0]
    assert grasp['pad_model'] == 'grid' and grasp['torsional_length'] is None
    assert grasp['success_rate'] == 1.0


def test_cli_plan_simulates_its_grasps_with_grid_pads(tmp_path):
    # quadgrasp plan --simulate takes the simulated pads as quadgrasp simulate does.
    from quadgrasp_ros import cli
    out = tmp_path / 'plan.json'
    status = cli.main(['plan', 'box', '--top', '1', '--simulate', '--trials', '1',
                       '--pad-model', 'grid', '--json', str(out)])
    assert status == 0
    grasp = json.loads(out.read_text())['results'][0]['grasps'][0]
    assert grasp['simulation']['pad_model'] == 'grid'
    assert grasp['simulation']['torsional_length'] is None
    assert grasp['simulation']['success_rate'] == 1.0
