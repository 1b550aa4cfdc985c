"""Tests of the ``quadgrasp`` command: results against the core, error paths, the ROS demo."""

import json
import subprocess
import sys

import numpy as np
from PIL import Image
import pytest
from quadgrasp_core.presentation import shapes
from quadgrasp_ros import cli
from quadgrasp_ros.cli_io import load_mesh

# A quick object with grasps, without rotational symmetry (a circular cylinder's end-ellipse
# axes are arbitrary, so any perturbation of the input may turn them).
OBJECT = 'elliptic_bottle'


def _run(argv, capsys):
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _files(directory):
    return sorted(p.name for p in directory.rglob('*') if p.is_file())


def _write_obj(path, vertices, faces):
    """Write an OBJ with full float precision (independent of trimesh's exporter)."""
    with open(path, 'w', encoding='ascii') as stream:
        for v in vertices:
            stream.write('v {:.17g} {:.17g} {:.17g}\n'.format(*v))
        for f in faces + 1:
            stream.write('f {} {} {}\n'.format(*f))


def _assert_png(path):
    image = Image.open(path)
    assert image.format == 'PNG' and image.size == (1200, 800)
    rgb = np.asarray(image.convert('RGB'))
    background = rgb[0, -1]
    differs = np.any(rgb != background, axis=2)
    assert np.count_nonzero(differs) > 0.05 * differs.size
    # Coloured (not grey) pixels: the regions.
    rgbf = rgb.astype(float)
    assert np.count_nonzero(rgbf.max(axis=2) - rgbf.min(axis=2) > 60) > 5000


@pytest.fixture(scope='module')
def core_plan():
    """Return (vertices, faces, gripper, PlanResult) of the core planner on the test object."""
    from quadgrasp_core.gripper import load_gripper
    from quadgrasp_core.grasping.planner import plan_grasps
    from quadgrasp_core.grasping.params import PlanParams
    vertices, faces = shapes.builtin_object(OBJECT)
    gripper = load_gripper('robotiq_2f85')
    from quadgrasp_core.objects import GraspableObject
    return vertices, faces, gripper, plan_grasps(GraspableObject.from_mesh(vertices, faces),
                                                 gripper, params=PlanParams(max_grasps=6))


@pytest.fixture(scope='module')
def plan_json(tmp_path_factory, core_plan):
    out = tmp_path_factory.mktemp('plan')
    code = cli.main(['plan', OBJECT, '--top', '6', '--json', str(out / 'plan.json'),
                     '--png', str(out / 'plan.png'), '--no-progress'])
    assert code == cli.EXIT_OK
    with open(out / 'plan.json', encoding='utf-8') as stream:
        return json.load(stream), out


def test_plan_json_matches_the_core_planner(plan_json, core_plan):
    document, _ = plan_json
    _, faces, gripper, result = core_plan
    assert document['format'] == 'quadgrasp-plan' and document['version'] == 1
    assert document['gripper']['name'] == gripper.name
    (entry,) = document['results']
    assert entry['mesh']['name'] == OBJECT and entry['mesh']['input_faces'] == len(faces)
    assert entry['success'] is True
    assert len(entry['grasps']) == len(result.grasps) > 0
    for mine, theirs in zip(entry['grasps'], result.grasps):
        assert mine['rank'] == theirs.rank
        assert np.allclose(mine['position'], theirs.position, rtol=0, atol=1e-12)
        assert np.allclose(mine['quaternion_xyzw'], theirs.quaternion_xyzw, atol=1e-12)
        assert np.allclose(mine['approach'], theirs.rotation[:, 2], atol=1e-12)
        assert mine['quality'] == pytest.approx(theirs.quality, rel=1e-12)
        assert mine['quality_l1'] == pytest.approx(theirs.quality_l1, rel=1e-12)
        assert mine['quality_linf'] == pytest.approx(theirs.quality_linf, rel=1e-12)
        assert mine['opening_width'] == pytest.approx(theirs.opening_width, rel=1e-12)
        assert mine['surface_id'] == theirs.surface_id
        assert mine['surface_type_id'] == int(theirs.surface_type)
        assert mine['surface_type'] == theirs.surface_type.name.lower()
        assert [c['pad'] for c in mine['contacts']] == ['-y', '+y']
        for contact, patch in zip(mine['contacts'], theirs.contacts):
            assert contact['area'] == pytest.approx(patch.area, rel=1e-12)
            assert contact['e_n'] == pytest.approx(patch.e_n, rel=1e-12)
    assert entry['counts'] == {k: int(v) for k, v in result.counts.items()}
    assert set(entry['timings']) == {'decomposition', *result.timings}
    assert entry['timings']['total'] >= entry['timings']['decomposition'] > 0.0
    # The quaternion is the rotation: rebuild the matrix from it independently.
    x, y, z, w = entry['grasps'][0]['quaternion_xyzw']
    matrix = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                       [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                       [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    assert np.allclose(matrix, result.grasps[0].rotation, atol=1e-9)


def test_plan_png_is_a_picture(plan_json):
    _, out = plan_json
    _assert_png(out / 'plan.png')


def test_scale_of_a_millimetre_copy_gives_the_same_grasps(tmp_path, capsys):
    vertices, faces = shapes.builtin_object(OBJECT)
    _write_obj(tmp_path / 'object_mm.obj', vertices * 1000.0, faces)
    # The body's grasps come in pairs from opposite sides whose qualities agree up to
    # round-off: the ranking ties them (1e-9 of the best quality) and orders them by candidate
    # index, so the millimetre copy ranks the same grasps first. The top 6 lie on the body
    # (the neck's grasps after them move by the OBJ file's rounding, micrometres).
    documents = {}
    for name, argv in (('m', [OBJECT]),
                       ('mm', [str(tmp_path / 'object_mm.obj'), '--scale', '0.001'])):
        code, out, err = _run(['plan'] + argv + ['--top', '6', '--json',
                                                 str(tmp_path / f'{name}.json')], capsys)
        assert code == cli.EXIT_OK, err
        with open(tmp_path / f'{name}.json', encoding='utf-8') as stream:
            documents[name] = json.load(stream)['results'][0]
    scaled, reference = documents['mm'], documents['m']
    assert scaled['mesh']['scale'] == 0.001
    assert np.allclose(scaled['mesh']['bounds'], reference['mesh']['bounds'], atol=1e-12)
    assert len(scaled['grasps']) == len(reference['grasps'])
    # Same grasps in metres, rank by rank.
    for mine, theirs in zip(scaled['grasps'], reference['grasps']):
        assert mine['rank'] == theirs['rank']
        assert mine['surface_id'] == theirs['surface_id']
        assert mine['surface_type'] == theirs['surface_type']
        assert np.allclose(mine['position'], theirs['position'], rtol=0, atol=1e-7)
        assert np.allclose(mine['quaternion_xyzw'], theirs['quaternion_xyzw'], atol=1e-6)
        # The copy's vertices differ from the original's in the last bit; the mesh contact's
        # ray grid (float32 intersection) can then hit a neighbouring face on a structured
        # mesh, so epsilon, areas and e_n agree to about 1e-4 (measured up to 5e-4 on this
        # object), not 1e-15. The ranking quality (the robustness, a fraction of 16 samples)
        # is the same.
        assert mine['quality'] == pytest.approx(theirs['quality'], rel=1e-6)
        assert mine['epsilon'] == pytest.approx(theirs['epsilon'], rel=1e-3)
        assert mine['opening_width'] == pytest.approx(theirs['opening_width'], rel=1e-6)
        for a, b in zip(mine['contacts'], theirs['contacts']):
            assert a['area'] == pytest.approx(b['area'], rel=2e-3)
            assert a['e_n'] == pytest.approx(b['e_n'], rel=2e-3)
    assert [g['rank'] for g in scaled['grasps']] == list(range(1, len(scaled['grasps']) + 1))


def test_plan_table_lists_every_grasp(tmp_path, capsys, core_plan):
    code, out, _ = _run(['plan', OBJECT, '--top', '6'], capsys)
    assert code == cli.EXIT_OK
    result = core_plan[3]
    lines = [line for line in out.splitlines() if line.strip()[:1].isdigit()]
    assert len(lines) == len(result.grasps)
    assert [line.split()[0] for line in lines] == [str(r) for r in range(1, len(lines) + 1)]
    assert f'{result.grasps[0].quality:.4f}' in lines[0]


def test_segment_json_matches_the_decomposition(tmp_path, capsys):
    from quadgrasp_core.decomposition import decompose
    vertices, faces = shapes.builtin_object('bottle')
    code, out, err = _run(['segment', 'bottle', '--json', str(tmp_path / 'seg.json'), '--png',
                           str(tmp_path / 'seg.png')], capsys)
    assert code == cli.EXIT_OK, err
    with open(tmp_path / 'seg.json', encoding='utf-8') as stream:
        document = json.load(stream)
    reference = decompose(vertices, faces)
    assert document['format'] == 'quadgrasp-segment'
    assert len(document['regions']) == len(reference.regions)
    for mine, region in zip(document['regions'], reference.regions):
        assert mine['id'] == region.id
        assert mine['type_id'] == int(region.surface_type)
        assert mine['faces'] == len(region.face_indices)
        assert mine['area'] == pytest.approx(region.area, rel=1e-12)
        assert np.allclose(mine['axes'], np.asarray(region.rotation).T, atol=1e-12)
        semi = [s if np.isfinite(s) else None for s in region.semi_axes]
        assert mine['semi_axes'][:2] == pytest.approx(semi[:2], rel=1e-12)
    # Areas of all regions add up to the mesh's area (independent: from the triangles).
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    total = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    assert sum(r['area'] for r in document['regions']) == pytest.approx(total, rel=1e-9)
    labels = np.array(document['face_labels'])
    assert labels.shape == (len(faces),)
    assert set(np.unique(labels[labels >= 0])) <= {r['id'] for r in document['regions']}
    _assert_png(tmp_path / 'seg.png')


def test_several_meshes_give_one_document_and_a_png_each(tmp_path, capsys):
    code, _, err = _run(['plan', 'can', 'bottle', '--top', '2', '--json',
                         str(tmp_path / 'all.json'), '--png', str(tmp_path / 'g.png')], capsys)
    assert code in (cli.EXIT_OK, cli.EXIT_NO_GRASP), err
    with open(tmp_path / 'all.json', encoding='utf-8') as stream:
        document = json.load(stream)
    assert [r['mesh']['name'] for r in document['results']] == ['can', 'bottle']
    assert _files(tmp_path) == ['all.json', 'g_bottle.png', 'g_can.png']


@pytest.mark.parametrize('suffix', ['stl', 'ply', 'glb', 'off'])
def test_mesh_formats_load_the_same_triangles(tmp_path, suffix):
    import trimesh
    vertices, faces = shapes.builtin_object('duck')
    path = tmp_path / f'duck.{suffix}'
    trimesh.Trimesh(vertices, faces, process=False).export(str(path))
    loaded = load_mesh(str(path))
    assert loaded.name == 'duck' and loaded.source == str(path)

    def area(v, f):
        a, b, c = (v[f[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()

    assert len(loaded.faces) == len(faces)
    assert area(loaded.vertices, loaded.faces) == pytest.approx(area(vertices, faces), rel=1e-6)


def test_stl_triangle_soup_plans_like_the_builtin(tmp_path, capsys):
    import trimesh
    vertices, faces = shapes.builtin_object(OBJECT)
    trimesh.Trimesh(vertices, faces, process=False).export(str(tmp_path / 'o.stl'))
    # Ranked by epsilon: the default robustness is a fraction of 16 perturbed samples, one of
    # which may flip between the copies and reorder near ties.
    code, out, err = _run(['plan', str(tmp_path / 'o.stl'), '--top', '8', '--metric', 'l1',
                           '--json', '-'], capsys)
    assert code == cli.EXIT_OK, err
    document = json.loads(out)  # --json -: the document alone on stdout
    reference = cli.main(['plan', OBJECT, '--top', '8', '--metric', 'l1', '--json',
                          str(tmp_path / 'r.json')])
    assert reference == cli.EXIT_OK
    with open(tmp_path / 'r.json', encoding='utf-8') as stream:
        expected = json.load(stream)['results'][0]
    got = document['results'][0]
    # STL stores float32 and no shared vertices: the intake merges them back.
    assert got['mesh']['input_vertices'] == 3 * len(faces)
    assert got['mesh']['vertices'] == expected['mesh']['vertices']
    # Float32 coordinates (relative error 6e-8) can move region borders, hence the covered
    # part of a cylinder (grasp positions by ~2 mm) and qualities by about 0.5 %.
    assert len(got['grasps']) == len(expected['grasps'])
    assert [g['quality'] for g in got['grasps']] == pytest.approx(
        [g['quality'] for g in expected['grasps']], rel=2e-2)
    for mine, theirs in zip(got['grasps'], expected['grasps']):
        assert mine['surface_type'] == theirs['surface_type']
        assert np.allclose(mine['position'], theirs['position'], rtol=0, atol=5e-3)


def test_no_grasp_exits_3_and_says_why(tmp_path, capsys):
    import yaml
    from quadgrasp_core.gripper import load_gripper
    values = load_gripper('robotiq_2f85').to_dict()
    values.update(name='tiny', max_opening=0.02)
    (tmp_path / 'tiny.yaml').write_text(yaml.safe_dump(values))
    code, out, err = _run(['plan', 'can', '--gripper', str(tmp_path / 'tiny.yaml'), '--json',
                           str(tmp_path / 'o.json'), '--png', str(tmp_path / 'o.png')], capsys)
    assert code == cli.EXIT_NO_GRASP, err
    with open(tmp_path / 'o.json', encoding='utf-8') as stream:
        entry = json.load(stream)['results'][0]
    assert entry['success'] is False and entry['grasps'] == []
    assert 'opening' in entry['message'] and entry['counts']['rejected_opening'] > 0
    assert entry['message'] in out
    _assert_png(tmp_path / 'o.png')


def test_millimetre_mesh_without_scale_gets_a_hint(tmp_path, capsys):
    vertices, faces = shapes.builtin_object('box')
    _write_obj(tmp_path / 'box_mm.obj', vertices * 1000.0, faces)
    code, _, err = _run(['segment', str(tmp_path / 'box_mm.obj')], capsys)
    assert code == cli.EXIT_OK
    assert 'warning' in err and '--scale 0.001' in err


def test_objects_lists_builtins_and_presets(capsys):
    code, out, _ = _run(['objects'], capsys)
    assert code == cli.EXIT_OK
    for name in shapes.BUILTIN_OBJECTS + ('robotiq_2f85', 'franka_hand'):
        assert name in out


def test_objects_catalogue_matches_the_built_objects(capsys):
    # `objects` prints a catalogue instead of building the objects (seconds): every line must
    # be what the built object gives.
    code, out, _ = _run(['objects'], capsys)
    assert code == cli.EXIT_OK
    lines = out.splitlines()[1:1 + len(shapes.BUILTIN_OBJECTS)]
    for name, line in zip(shapes.BUILTIN_OBJECTS, lines):
        vertices, faces = shapes.builtin_object(name)
        size = (vertices.max(axis=0) - vertices.min(axis=0)) * 1000.0
        assert line.split() == [name, str(len(faces)), 'faces', f'{size[0]:.0f}', 'x',
                                f'{size[1]:.0f}', 'x', f'{size[2]:.0f}', 'mm']


def _modules_after(argv, repo_root):
    """Return the top-level modules a fresh process has imported after ``main(argv)``."""
    program = ('import contextlib, io, sys\n'
               'from quadgrasp_ros.cli import main\n'
               'with contextlib.redirect_stdout(io.StringIO()):\n'
               f'    code = main({argv!r})\n'
               'print(code, " ".join(sorted({m.split(".")[0] for m in sys.modules})))\n')
    completed = subprocess.run([sys.executable, '-c', program], cwd=repo_root,
                               capture_output=True, text=True, timeout=300)
    code, modules = completed.stdout.split(' ', 1)
    assert int(code) == cli.EXIT_OK, completed.stderr
    return set(modules.split())


def test_commands_import_only_what_they_use(tmp_path, repo_root):
    heavy = {'numpy', 'yaml', 'numba', 'scipy', 'trimesh', 'matplotlib', 'rclpy',
             'msg_adapters'}
    assert not _modules_after(['--help'], repo_root) & heavy
    assert not _modules_after(['objects'], repo_root) & heavy
    vertices, faces = shapes.builtin_object('box')
    _write_obj(tmp_path / 'box.obj', vertices, faces)
    planned = _modules_after(['plan', str(tmp_path / 'box.obj')], repo_root)
    assert {'numba', 'trimesh'} <= planned  # the planner's own
    assert not planned & {'matplotlib', 'rclpy', 'msg_adapters'}  # pictures and ROS: unused


# ---- error paths: one line on stderr, non-zero exit, no output file ----

def _assert_clean_failure(code, err, directory, expected_files, *fragments):
    assert code != 0
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[0]
    assert _files(directory) == sorted(expected_files)


@pytest.mark.parametrize('command', ['plan', 'segment'])
def test_missing_file(tmp_path, capsys, command):
    code, _, err = _run([command, str(tmp_path / 'nope.stl'), '--json',
                         str(tmp_path / 'o.json'), '--png', str(tmp_path / 'o.png')], capsys)
    _assert_clean_failure(code, err, tmp_path, [], 'nope.stl', 'no such file')
    assert code == cli.EXIT_ERROR


@pytest.mark.parametrize('content', [b'solid junk\nthis is not an stl\n', b'\x00\x01garbage',
                                     b''])
def test_unreadable_mesh(tmp_path, capsys, content):
    (tmp_path / 'bad.stl').write_bytes(content)
    code, _, err = _run(['plan', str(tmp_path / 'bad.stl'), '--json', str(tmp_path / 'o.json')],
                        capsys)
    _assert_clean_failure(code, err, tmp_path, ['bad.stl'], 'cannot read mesh', 'bad.stl')


def test_mesh_without_faces(tmp_path, capsys):
    (tmp_path / 'points.obj').write_text('v 0 0 0\nv 1 0 0\nv 0 1 0\n')
    code, _, err = _run(['segment', str(tmp_path / 'points.obj'), '--png',
                         str(tmp_path / 'o.png')], capsys)
    _assert_clean_failure(code, err, tmp_path, ['points.obj'], 'no triangles')


def test_degenerate_mesh_is_a_clean_error(tmp_path, capsys):
    # Every triangle has zero area: the core's intake rejects it.
    (tmp_path / 'flat.obj').write_text('v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n')
    code, _, err = _run(['plan', str(tmp_path / 'flat.obj'), '--json', str(tmp_path / 'o.json'),
                         '--png', str(tmp_path / 'o.png')], capsys)
    _assert_clean_failure(code, err, tmp_path, ['flat.obj'], 'flat.obj')


def test_bad_gripper_file(tmp_path, capsys):
    (tmp_path / 'g.yaml').write_text('name: broken\nmax_opening: 0.08\n')
    code, _, err = _run(['plan', OBJECT, '--gripper', str(tmp_path / 'g.yaml'), '--json',
                         str(tmp_path / 'o.json')], capsys)
    _assert_clean_failure(code, err, tmp_path, ['g.yaml'], '--gripper', 'missing')


def test_gripper_file_that_is_not_yaml(tmp_path, capsys):
    (tmp_path / 'g.yaml').write_text('a: b\n  c\nd: [\n')
    code, _, err = _run(['plan', OBJECT, '--gripper', str(tmp_path / 'g.yaml'), '--png',
                         str(tmp_path / 'o.png')], capsys)
    _assert_clean_failure(code, err, tmp_path, ['g.yaml'], 'cannot read gripper file')


def test_unknown_gripper_preset(tmp_path, capsys):
    code, _, err = _run(['plan', OBJECT, '--gripper', 'robotiq_9000', '--png',
                         str(tmp_path / 'o.png')], capsys)
    _assert_clean_failure(code, err, tmp_path, [], 'robotiq_9000')


@pytest.mark.parametrize('argv, fragment', [
    (['plan', OBJECT, '--top', '0'], '--top'),
    (['plan', OBJECT, '--scale', '-1'], '--scale'),
    (['plan', OBJECT, '--scale', 'nan'], '--scale'),
    (['plan', OBJECT, '--timeout', '0'], '--timeout'),
    (['plan', 'teapot'], 'not a built-in object'),
    (['demo', '--object', 'teapot'], 'not a built-in object'),
])
def test_bad_values(tmp_path, capsys, argv, fragment):
    code, _, err = _run(argv + ['--json' if argv[0] != 'demo' else '--png',
                                str(tmp_path / 'o.out')], capsys)
    _assert_clean_failure(code, err, tmp_path, [], fragment)
    assert code == cli.EXIT_ERROR


@pytest.mark.parametrize('argv', [[], ['frobnicate'], ['plan'], ['plan', OBJECT, '--top', 'x'],
                                  ['segment', 'a', 'b']])
def test_bad_usage(capsys, argv):
    code, _, err = _run(argv, capsys)
    assert code == cli.EXIT_USAGE
    assert len([line for line in err.splitlines() if line.strip()]) == 1


def test_output_path_is_a_directory(tmp_path, capsys):
    (tmp_path / 'adir').mkdir()
    code, _, err = _run(['plan', OBJECT, '--json', str(tmp_path / 'adir')], capsys)
    _assert_clean_failure(code, err, tmp_path, [], 'directory')


def test_entry_point_runs_as_a_program(tmp_path, repo_root):
    completed = subprocess.run(
        [sys.executable, '-m', 'quadgrasp_ros.cli', 'plan', str(tmp_path / 'missing.ply')],
        cwd=repo_root, capture_output=True, text=True, timeout=120)
    assert completed.returncode == cli.EXIT_ERROR
    assert completed.stderr.strip().count('\n') == 0 and 'no such file' in completed.stderr


# ---- the ROS demo ----

def test_demo_runs_start_to_finish(tmp_path, capsys):
    png = tmp_path / 'pictures' / 'demo.png'
    code, out, err = _run(['demo', '--object', 'can', '--top', '3', '--png', str(png),
                           '--no-progress'], capsys)
    assert code == cli.EXIT_OK, err
    assert 'SUCCESS' in out and 'demo wall time' in out
    rows = [line for line in out.splitlines() if line.strip()[:1].isdigit()]
    assert len(rows) == 3
    _assert_png(png)


def test_demo_with_a_bad_gripper_fails_before_ros(tmp_path, capsys):
    code, _, err = _run(['demo', '--gripper', str(tmp_path / 'none.yaml'), '--png',
                         str(tmp_path / 'd.png')], capsys)
    _assert_clean_failure(code, err, tmp_path, [], 'none.yaml', 'does not exist')


@pytest.mark.parametrize('text, fragment', [
    ('v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n', 'non-finite'),
    ('v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n', 'oor.obj'),
])
def test_bad_coordinates_and_indices(tmp_path, capsys, text, fragment):
    (tmp_path / 'oor.obj').write_text(text)
    code, _, err = _run(['plan', str(tmp_path / 'oor.obj'), '--json', str(tmp_path / 'o.json')],
                        capsys)
    _assert_clean_failure(code, err, tmp_path, ['oor.obj'], fragment)


def test_segment_and_plan_work_without_ros(tmp_path, repo_root):
    # Make every ROS import fail: the offline commands must not need them.
    program = (
        'import sys\n'
        'for name in ("rclpy", "quadgrasp_interfaces", "shape_msgs", "geometry_msgs",\n'
        '             "visualization_msgs", "msg_adapters"):\n'
        '    sys.modules[name] = None\n'
        'from quadgrasp_ros.cli import main\n'
        f'code = main(["plan", "can", "--top", "1", "--json", {str(tmp_path / "p.json")!r}])\n'
        f'code += main(["segment", "box", "--json", {str(tmp_path / "s.json")!r}])\n'
        'sys.exit(code)\n')
    completed = subprocess.run([sys.executable, '-c', program], cwd=repo_root,
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    assert _files(tmp_path) == ['p.json', 's.json']


def test_planning_timeout_is_a_clean_error(tmp_path, capsys):
    code, _, err = _run(['plan', OBJECT, '--timeout', '1e-6', '--json', str(tmp_path / 'o.json'),
                         '--png', str(tmp_path / 'o.png')], capsys)
    _assert_clean_failure(code, err, tmp_path, [], 'timed out', '--timeout')
