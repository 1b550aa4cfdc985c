"""Tests of the MuJoCo physics check against closed forms (quadgrasp_core.simulation)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.simulation import box_inertia
from quadgrasp_core.simulation import convex_pieces
from quadgrasp_core.simulation import GraspSimulator
from quadgrasp_core.simulation import mass_properties
from quadgrasp_core.simulation import Protocol
from quadgrasp_core.simulation import simulate_grasp
from quadgrasp_core.simulation.model import import_mujoco
import trimesh

try:  # through the package, so that MUJOCO_GL=egl is chosen before MuJoCo loads
    import_mujoco()
except ImportError:
    pytest.skip('mujoco is not installed', allow_module_level=True)

G = 9.81
# Approach from above (gripper z = world -z), closing along world +y, gripper x = world -x.
TOP_DOWN = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
# Short protocol for the closed-form checks: a slow, short lift (peak acceleration
# 5.77 * 0.02 / 1.0^2 = 0.12 m/s^2, 1 % of g), a short hold, no shaking, no noise.
QUIET = Protocol(lift_height=0.02, lift_time=1.0, hold_time=0.5, shake_cycles=0,
                 position_noise=0.0, angle_noise=0.0)


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85')


@pytest.fixture(scope='module')
def cube_simulator(gripper):
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    return GraspSimulator(cube.vertices, cube.faces, gripper, mass=0.2, protocol=QUIET,
                          cache_dir=False)


def test_box_mass_properties_match_closed_form():
    extents = (0.04, 0.06, 0.1)
    box = trimesh.creation.box(extents)
    box.apply_translation((0.01, -0.02, 0.03))
    result = mass_properties(box.vertices, box.faces, density=500.0)
    mass = 500.0 * 0.04 * 0.06 * 0.1
    assert result.mass == pytest.approx(mass, rel=1e-9)
    np.testing.assert_allclose(result.center_of_mass, (0.01, -0.02, 0.03), atol=1e-12)
    np.testing.assert_allclose(result.inertia, box_inertia(mass, extents), rtol=1e-9,
                               atol=1e-15)
    assert result.warning == ''


def test_open_mesh_uses_convex_hull_with_warning():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    opened = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)
    result = mass_properties(opened.vertices, opened.faces, density=1000.0)
    assert result.mass == pytest.approx(1000.0 * 0.05 ** 3, rel=1e-9)
    assert 'not closed' in result.warning


def test_convex_pieces_are_cached(tmp_path):
    # Two separate boxes: closed but far from convex, so CoACD runs.
    left = trimesh.creation.box((0.02, 0.02, 0.02))
    right = trimesh.creation.box((0.02, 0.02, 0.02))
    right.apply_translation((0.05, 0.0, 0.0))
    both = trimesh.util.concatenate([left, right])
    first = convex_pieces(both.vertices, both.faces, cache_dir=tmp_path)
    assert first.method == 'coacd' and not first.cached
    assert len(first.vertices) >= 2
    assert len(list(tmp_path.glob('*.npz'))) == 1
    second = convex_pieces(both.vertices, both.faces, cache_dir=tmp_path)
    assert second.cached
    for a, b in zip(first.vertices, second.vertices):
        np.testing.assert_array_equal(a, b)
    cube = trimesh.creation.box((0.03, 0.03, 0.03))
    assert convex_pieces(cube.vertices, cube.faces, cache_dir=tmp_path).method == 'convex_hull'


def test_pad_penetration_follows_winkler_stiffness(cube_simulator, gripper):
    # Penetration of a pad pressed with F onto a flat face = F / (pad_stiffness * pad area).
    result = cube_simulator.simulate((0, 0, 0), TOP_DOWN, 0.04, grip_force=20.0,
                                     protocol=Protocol(shake_cycles=0, hold_time=0.1,
                                                       lift_height=0.01))
    assert result.success
    stiffness = gripper.pad_stiffness * gripper.pad_width * gripper.pad_length
    assert result.pad_stiffness == pytest.approx(stiffness)
    data = cube_simulator.sim.data
    depths = -np.array([data.contact.dist[i] for i in range(data.ncon)])
    assert len(depths) == 2
    np.testing.assert_allclose(depths, 20.0 / stiffness, rtol=0.05)


def _holds(simulator, force, **options):
    result = simulator.simulate(options.pop('position', (0, 0, 0)), TOP_DOWN,
                                options.pop('width', 0.04), grip_force=force, **options)
    return result.trials[0]


def test_box_slips_at_coulomb_limit(cube_simulator):
    # Gravity along gripper x, perpendicular to the closing axis: two pads hold m g when
    # 2 mu F >= m g.
    protocol = dataclass_replace(QUIET, gravity='-x')
    mu = 0.5
    expected = 0.2 * G / (2.0 * mu)
    low, high = 0.5 * expected, 2.0 * expected
    assert not _holds(cube_simulator, low, friction=mu, protocol=protocol).success
    assert _holds(cube_simulator, high, friction=mu, protocol=protocol).success
    for _ in range(5):
        middle = 0.5 * (low + high)
        if _holds(cube_simulator, middle, friction=mu, protocol=protocol).success:
            high = middle
        else:
            low = middle
    threshold = 0.5 * (low + high)
    assert threshold == pytest.approx(expected, rel=0.15)


def dataclass_replace(protocol, **changes):
    import dataclasses
    return dataclasses.replace(protocol, **changes)


def test_off_centre_rod_turns_past_torsional_limit(gripper):
    # A 200 x 20 x 20 mm rod along world x, grasped d = 50 mm from its centre; gravity -z is
    # perpendicular to the rod and to the closing axis (y), so the weight's torque m g d acts
    # about the closing axis. Each pad carries f_t = m g / 2 and tau = m g d / 2; MuJoCo's
    # elliptic cone with sliding friction mu and torsional friction mu e_n holds while
    # (f_t / mu)^2 + (tau / (mu e_n))^2 <= F^2, so the limit grip force is
    # F* = m g / (2 mu) sqrt(1 + (d / e_n)^2).
    rod = trimesh.creation.box((0.2, 0.02, 0.02))
    mass, mu, e_n, d = 0.1, 0.5, 0.005, 0.05
    simulator = GraspSimulator(rod.vertices, rod.faces, gripper, mass=mass, protocol=QUIET,
                               cache_dir=False)
    limit = mass * G / (2.0 * mu) * math.sqrt(1.0 + (d / e_n) ** 2)
    options = {'position': (d, 0.0, 0.0), 'width': 0.02, 'friction': mu,
               'torsional_length': e_n}
    below = _holds(simulator, 0.5 * limit, **dict(options))
    assert not below.success
    assert below.slip_angle > math.radians(10.0)
    assert below.reason in ('rotated', 'dropped_lifting', 'dropped_holding')
    above = _holds(simulator, 2.0 * limit, **dict(options))
    assert above.success, above
    assert above.slip_angle < math.radians(1.0)


def test_a_contact_on_the_finger_face_beside_the_pad_resists_torsion(gripper):
    # A 200 x 20 x 4 mm rod of 20 g along world x, its end 0.5 mm beyond the pad's width edge:
    # the ellipsoid pad misses it, the finger box's inner face (the pad layer beside the
    # ellipsoid) holds it, d = 99 mm from the centre of mass. With the pad's friction on that
    # face the off-centre rod's closed form holds, F* = m g / (2 mu) sqrt(1 + (d / e_n)^2):
    # it turns below F* and holds above it. With sliding friction only (no torsion) a point
    # contact holds no torque about the closing axis, and it turned or dropped at 2 F*.
    rod = trimesh.creation.box((0.2, 0.02, 0.004))
    mass, mu, e_n, d = 0.02, 0.5, 0.005, 0.099
    simulator = GraspSimulator(rod.vertices, rod.faces, gripper, mass=mass, protocol=QUIET,
                               cache_dir=False)
    limit = mass * G / (2.0 * mu) * math.sqrt(1.0 + (d / e_n) ** 2)
    options = {'position': (-0.1 - 0.5 * gripper.pad_width - 0.0005, 0.0, 0.0),
               'width': 0.02, 'friction': mu, 'torsional_length': e_n}
    below = _holds(simulator, 0.5 * limit, **dict(options))
    assert not below.success
    above = _holds(simulator, 1.5 * limit, **dict(options))
    assert above.success, above
    assert above.slip_angle < math.radians(1.0)


def test_grasp_beside_the_object_has_no_contact(cube_simulator):
    trial = _holds(cube_simulator, 10.0, position=(0.0, 0.0, 0.2))
    assert trial.reason == 'no_contact'


def test_grasp_narrower_than_the_object_collides_at_start(gripper):
    # A tall bar (40 mm across the closing axis, 200 mm along the approach): the fingers of a
    # 20 mm grasp are inside it even at the pre-grasp pose.
    bar = trimesh.creation.box((0.03, 0.04, 0.2))
    simulator = GraspSimulator(bar.vertices, bar.faces, gripper, mass=0.2, protocol=QUIET,
                               cache_dir=False)
    trial = _holds(simulator, 10.0, width=0.02)
    assert trial.reason == 'collision_at_start'
    assert trial.sim_time == 0.0


def test_opening_beyond_the_stroke_is_over_stroke(cube_simulator, gripper):
    width = gripper.max_opening - 0.004  # + 2 * 5 mm clearance > max_opening
    assert _holds(cube_simulator, 10.0, width=width).reason == 'over_stroke'
    assert _holds(cube_simulator, 10.0, width=gripper.max_opening + 0.01).reason == \
        'over_stroke'


def test_fixed_seed_gives_identical_trials(gripper):
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    protocol = dataclass_replace(QUIET, position_noise=0.003, angle_noise=math.radians(3.0))
    runs = [simulate_grasp(cube.vertices, cube.faces, gripper, (0, 0, 0), TOP_DOWN, 0.04,
                           mass=0.1, trials=3, seed=7, protocol=protocol, cache_dir=False)
            for _ in range(2)]
    first, second = ([dict(t.to_dict(), wall_time=None) for t in run.trials] for run in runs)
    assert first == second
    assert first[1]['position_noise'] != first[2]['position_noise']
    assert runs[0].success_rate == runs[1].success_rate


@pytest.mark.parametrize('changes', [
    {'position': (float('nan'), 0.0, 0.0)},
    {'rotation': np.eye(3) * 2.0},
    {'mass': -0.1},
    {'trials': 0},
    {'opening_width': -0.01},
    {'grip_force': 0.0},
])
def test_bad_inputs_raise_parameter_error(gripper, changes):
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    arguments = {'position': (0.0, 0.0, 0.0), 'rotation': TOP_DOWN, 'opening_width': 0.04,
                 'mass': 0.1, 'cache_dir': False, 'protocol': QUIET}
    arguments.update(changes)
    with pytest.raises(ParameterError):
        simulate_grasp(cube.vertices, cube.faces, gripper, **arguments)


def test_protocol_rejects_bad_values():
    with pytest.raises(ParameterError):
        Protocol(gravity='down')
    with pytest.raises(ParameterError):
        Protocol(hold_time=-1.0)


def test_importing_the_package_does_not_import_mujoco(repo_root):
    code = ('import sys, quadgrasp_core.simulation, quadgrasp_ros.cli_simulate; '
            'print("mujoco" in sys.modules, "coacd" in sys.modules)')
    output = subprocess.run([sys.executable, '-c', code], cwd=repo_root, check=True,
                            capture_output=True, text=True).stdout.split()
    assert output == ['False', 'False']


def write_cube_plan(tmp_path, gripper):
    """Write a 40 mm cube mesh and a plan of one top-down grasp across it; return both paths."""
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    mesh_path = tmp_path / 'cube.obj'
    cube.export(mesh_path)
    # Gripper frame = TOP_DOWN: quaternion (x, y, z, w) of a half turn about world y.
    plan = {'format': 'quadgrasp-plan', 'version': 1, 'gripper': gripper.to_dict(),
            'results': [{'mesh': {'name': 'cube', 'source': str(mesh_path), 'scale': 1.0},
                         'grasps': [{'rank': 1, 'position': [0, 0, 0],
                                     'quaternion_xyzw': [0, 1, 0, 0], 'opening_width': 0.04,
                                     'quality': 0.1}]}]}
    plan_path = tmp_path / 'plan.json'
    plan_path.write_text(json.dumps(plan))
    return mesh_path, plan_path


def test_cli_simulates_a_plan(tmp_path, gripper):
    from quadgrasp_ros import cli_simulate
    mesh_path, plan_path = write_cube_plan(tmp_path, gripper)
    out = tmp_path / 'sim.json'
    png = tmp_path / 'sim.png'
    from quadgrasp_ros import cli
    status = cli.main(['simulate', str(mesh_path), '--grasps', str(plan_path), '--trials', '2',
                       '--mass', '0.1', '--json', str(out), '--png', str(png)])
    assert status == 0
    document = json.loads(out.read_text())
    assert document['format'] == 'quadgrasp-simulate' and document['version'] == 1
    assert document['grasps'][0]['rank'] == 1
    assert document['grasps'][0]['success_rate'] == 1.0
    assert png.stat().st_size > 1000
    with pytest.raises(cli_simulate.SimulateError):
        cli_simulate.load_plan(str(mesh_path), str(mesh_path))


def test_real_scan_grasp(shared_meshes_dir, gripper, tmp_path):
    # The planner's rank-1 grasp of the 16k-face YCB screwdriver scan (across the handle).
    mesh = trimesh.load(shared_meshes_dir / 'ycb_phillips_screwdriver.obj', force='mesh')
    rotation = np.array([[-0.45372458, 0.01284969, -0.89104932],
                         [0.88871422, 0.08028144, -0.45137781],
                         [0.06573466, -0.99668941, -0.04784537]])
    simulator = GraspSimulator(mesh.vertices, mesh.faces, gripper,
                               protocol=Protocol(clearance=0.003), cache_dir=tmp_path)
    assert simulator.pieces.method == 'coacd'
    result = simulator.simulate((0.02060496, 0.03122307, 0.01728092), rotation, 0.03362,
                                grip_force=10.0)
    assert result.trials[0].reason == 'success', result.trials[0]
    assert result.trials[0].wall_time < 5.0


def test_a_ring_held_across_its_concave_inner_side_counts_as_touched():
    # The inner side of a ring is concave across the pad: the flat pad touches it at its
    # edges, where the model's ellipsoid pad has receded behind the finger's face, so the
    # finger box touches it. Counted as the pad's touch, the top-down grasp across the tube
    # lifts the ring; before, every such trial ended as no_contact with both fingers on it.
    from quadgrasp_core.grasping.planner import plan_grasps
    from quadgrasp_core.grasping.params import PlanParams
    from quadgrasp_core.objects import GraspableObject
    from quadgrasp_core.presentation import shapes
    from quadgrasp_core.scene import lowest_support_plane, Scene
    vertices, faces = shapes.torus()
    gripper = load_gripper('robotiq_2f85').with_overrides(grip_force=10.0)
    plan = plan_grasps(Scene.of(GraspableObject.from_mesh(vertices, faces),
                                lowest_support_plane(vertices)), gripper,
                       PlanParams(max_grasps=1))
    grasp = plan.grasps[0]
    result = simulate_grasp(vertices, faces, gripper, grasp.position, grasp.rotation,
                            grasp.opening_width, mass=plan.mass,
                            center_of_mass=plan.center_of_mass, trials=1, seed=0,
                            friction=0.5, grip_force=10.0)
    assert result.trials[0].reason != 'no_contact'
    assert result.trials[0].success, result.trials[0].reason
