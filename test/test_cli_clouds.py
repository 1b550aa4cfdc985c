"""``quadgrasp plan CLOUD`` and ``quadgrasp segment CLOUD``: the JSON, the picture, the errors."""

import json

from cloud_scenes import two_object_scene, VIEWPOINT
import numpy as np
from PIL import Image
import pytest
from quadgrasp_core.clouds.files import write_npy, write_pcd
from quadgrasp_ros import cli

VIEW = ','.join(str(v) for v in VIEWPOINT)


@pytest.fixture(scope='module')
def cloud_file(tmp_path_factory):
    points, _ = two_object_scene()
    path = tmp_path_factory.mktemp('clouds') / 'table.npy'
    write_npy(path, points)
    return path


def test_plan_cloud_writes_one_result_per_object_in_the_cloud_frame(
        cloud_file, tmp_path, capsys):
    out = tmp_path / 'plan.json'
    png = tmp_path / 'plan.png'
    code = cli.main(['plan', str(cloud_file), '--viewpoint', VIEW, '--top', '3',
                     '--json', str(out), '--png', str(png)])
    printed = capsys.readouterr().out
    assert code == cli.EXIT_OK, printed
    document = json.loads(out.read_text())
    assert document['format'] == 'quadgrasp-plan' and document['version'] == 2
    assert document['input'] == 'cloud'
    scene = document['scene']
    assert np.allclose(scene['support_plane'][:3], [0.0, 0.0, 1.0], atol=2e-3)
    assert scene['objects'] == 2 and np.allclose(scene['viewpoint'], VIEWPOINT)
    assert {'segment', 'complete', 'plan', 'total'} <= set(scene['timings'])
    assert [r['object']['id'] for r in document['results']] == [0, 1]
    for result in document['results']:
        low, high = np.array(result['object']['bounds'])
        assert result['object']['points'] > 40
        assert 1 <= len(result['grasps']) <= 3
        for grasp in result['grasps']:
            assert grasp['object_id'] == result['object']['id']
            assert 0.0 <= grasp['observed'] <= 1.0 and 0.0 <= grasp['shadow'] <= 0.5
            # Cloud frame: the grasp centre lies by its object (within a gripper's reach).
            assert np.all(np.array(grasp['position']) > low - 0.05)
            assert np.all(np.array(grasp['position']) < high + 0.05)
    assert 'object 0:' in printed and 'object 1:' in printed
    with Image.open(png) as picture:
        assert picture.size[0] > 300


def test_plan_one_object_by_id_and_segment(cloud_file, tmp_path, capsys):
    out = tmp_path / 'one.json'
    assert cli.main(['plan', str(cloud_file), '--viewpoint', VIEW, '--object', '1',
                     '--json', str(out)]) == cli.EXIT_OK
    assert [r['object']['id'] for r in json.loads(out.read_text())['results']] == [1]
    seg = tmp_path / 'seg.json'
    assert cli.main(['segment', str(cloud_file), '--viewpoint', VIEW,
                     '--json', str(seg)]) == cli.EXIT_OK
    document = json.loads(seg.read_text())
    assert document['scene']['objects'] == 2 and len(document['objects']) == 2
    capsys.readouterr()


@pytest.mark.parametrize('argv, message', [
    (['--object', '7'], 'object 7'),
    (['--viewpoint', '1,2'], '--viewpoint'),
])
def test_bad_cloud_options_fail_with_the_reason(cloud_file, capsys, argv, message):
    code = cli.main(['plan', str(cloud_file), '--viewpoint', VIEW] + argv)
    assert code == cli.EXIT_ERROR
    assert message in capsys.readouterr().err


def test_cloud_without_a_table_fails_clearly(tmp_path, capsys):
    path = tmp_path / 'blob.pcd'
    write_pcd(path, np.random.default_rng(0).uniform(-0.15, 0.15, (2000, 3)))
    assert cli.main(['plan', str(path)]) == cli.EXIT_ERROR
    assert 'no support plane' in capsys.readouterr().err


def test_scene_writes_a_rendered_cloud_that_segments_into_its_objects(tmp_path, capsys):
    path = tmp_path / 'table.pcd'
    assert cli.main(['scene', str(path), '--objects', 'can,box', '--seed', '3']) == cli.EXIT_OK
    seg = tmp_path / 'seg.json'
    assert cli.main(['segment', str(path), '--json', str(seg)]) == cli.EXIT_OK
    document = json.loads(seg.read_text())
    assert document['scene']['points']['input'] == 640 * 480
    assert document['scene']['objects'] == 2
    # The table plane's normal points to the camera at the origin: d > 0.
    assert document['scene']['support_plane'][3] > 0.0
    assert cli.main(['scene', str(tmp_path / 'x.txt')]) == cli.EXIT_ERROR
    assert '.npy or .pcd' in capsys.readouterr().err
