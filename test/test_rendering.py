"""Tests of the headless PNG rendering of decompositions and grasps."""

import numpy as np
from PIL import Image
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.presentation import rendering
from quadgrasp_core.presentation import shapes


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85')


@pytest.fixture(scope='module')
def box_regions():
    """Return a box with one region per side: sides +-x are ellipsoid-typed, others planes."""
    vertices, faces = shapes.box((0.06, 0.08, 0.12), resolution=12)
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    normals = np.cross(b - a, c - a)
    axis = np.argmax(np.abs(normals), axis=1)
    positive = normals[np.arange(len(faces)), axis] > 0
    labels = axis * 2 + positive
    types = np.array([2, 2, 1, 1, 1, 1])  # regions 0, 1 (the x sides) typed ellipsoid
    return vertices, faces, labels, types


def _grasp(rank, z, quality):
    # Approach -z from above is not used here: close along x, approach along +y, at height z.
    rotation = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return {'rank': rank, 'position': np.array([0.0, 0.0, z]), 'rotation': rotation,
            'quality': quality, 'opening_width': 0.06, 'surface_type': 1}


def _pixels(path):
    image = Image.open(path)
    assert image.format == 'PNG'
    return np.asarray(image.convert('RGB')).astype(np.float64) / 255.0


def _count(rgb, color, tolerance=0.06):
    return int(np.count_nonzero(np.abs(rgb - np.asarray(color)).max(axis=2) < tolerance))


def test_png_shows_region_colours_and_grasps(tmp_path, box_regions, gripper):
    vertices, faces, labels, types = box_regions
    plain = tmp_path / 'plain.png'
    drawn = tmp_path / 'drawn.png'
    rendering.render_png(plain, vertices, faces, face_labels=labels, region_types=types,
                         title='box')
    rendering.render_png(drawn, vertices, faces, face_labels=labels, region_types=types,
                         grasps=[_grasp(1, 0.09, 0.031), _grasp(2, 0.03, 0.022)],
                         gripper=gripper, title='box', subtitle='two grasps')
    rgb_plain, rgb = _pixels(plain), _pixels(drawn)
    assert rgb.shape == (800, 1200, 3)
    # Not blank: far from all white.
    assert np.count_nonzero(rgb.min(axis=2) < 0.9) > 0.05 * rgb.shape[0] * rgb.shape[1]
    # The legend swatches are unshaded surface colours: plane blue and ellipsoid orange.
    assert _count(rgb, rendering.SURFACE_COLORS[1], 0.02) > 200
    assert _count(rgb, rendering.SURFACE_COLORS[2], 0.02) > 200
    # Shaded faces: blue-dominated and orange-dominated pixels in the 3D panel.
    panel = rgb[:, :800]
    blue = (panel[..., 2] > panel[..., 0] + 0.2) & (panel[..., 2] > 0.3)
    orange = (panel[..., 0] > panel[..., 2] + 0.3) & (panel[..., 1] > 0.1)
    assert np.count_nonzero(blue) > 5000
    assert np.count_nonzero(orange) > 1000
    # The second grasp's crimson appears only when grasps are drawn.
    crimson = rendering.GRASP_COLORS[1]
    assert _count(rgb_plain, crimson, 0.15) < 20
    assert _count(rgb, crimson, 0.15) > 300


def test_plain_mesh_without_decomposition(tmp_path):
    vertices, faces = shapes.sphere(0.04, subdivisions=2)
    path = rendering.render_png(tmp_path / 'sub' / 'sphere.png', vertices, faces,
                                title='sphere')
    rgb = _pixels(path)
    grey = (np.abs(rgb[..., 0] - rgb[..., 2]) < 0.05) & (rgb.max(axis=2) < 0.85) & (
        rgb.max(axis=2) > 0.2)
    assert np.count_nonzero(grey[:, :800]) > 20000


def test_gripper_boxes_follow_the_gripper_frame(gripper):
    opening = 0.05
    pads, fingers, palm = rendering.gripper_boxes(gripper, opening)
    # Pads: facing each other at y = -+opening/2, pad_width along x by pad_length along z.
    assert np.allclose(pads[0, :, 1], -opening / 2) and np.allclose(pads[1, :, 1], opening / 2)
    for pad in pads:
        assert np.ptp(pad[:, 0]) == pytest.approx(gripper.pad_width)
        assert np.ptp(pad[:, 2]) == pytest.approx(gripper.pad_length)
        assert np.allclose(pad.mean(axis=0)[[0, 2]], 0.0)
    # Fingers: from the palm face to the fingertip, outside the pads, finger_thickness thick.
    for side, finger in zip((-1, 1), fingers):
        assert finger[:, 2].max() == pytest.approx(gripper.fingertip_z)
        assert finger[:, 2].min() == pytest.approx(gripper.palm_z)
        assert np.ptp(finger[:, 1]) == pytest.approx(gripper.finger_thickness)
        inner = finger[:, 1][np.argmin(np.abs(finger[:, 1]))]
        assert inner == pytest.approx(side * opening / 2)
        assert np.ptp(finger[:, 0]) == pytest.approx(gripper.finger_width)
    assert np.allclose(palm[:, 2], gripper.palm_z)
    assert np.ptp(palm[:, 1]) == pytest.approx(gripper.palm_width)
    assert np.ptp(palm[:, 0]) == pytest.approx(gripper.palm_depth)


def test_save_failure_leaves_no_file_and_keeps_an_old_one(tmp_path):
    vertices, faces = shapes.sphere(0.04, subdivisions=1)
    figure = rendering.render_figure(vertices, faces)

    class Broken:
        def savefig(self, *args, **kwargs):
            raise RuntimeError('disk full')

    target = tmp_path / 'out.png'
    with pytest.raises(RuntimeError):
        rendering.save_png(Broken(), target)
    assert list(tmp_path.iterdir()) == []
    target.write_bytes(b'old')
    with pytest.raises(RuntimeError):
        rendering.save_png(Broken(), target)
    assert target.read_bytes() == b'old' and len(list(tmp_path.iterdir())) == 1
    rendering.save_png(figure, target)
    assert target.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('change', [
    {'vertices': np.zeros((0, 3))},
    {'vertices': np.full((4, 3), np.nan)},
    {'faces': np.array([[0, 1, 9]])},
    {'face_labels': np.zeros(3, dtype=int), 'region_types': [1]},
    {'face_labels': np.zeros(4, dtype=int), 'region_types': [42]},
    {'grasps': [_grasp(1, 0.0, 0.1)]},
])
def test_bad_input_raises_parameter_error(change):
    arguments = {'vertices': np.eye(4, 3), 'faces': np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1],
                                                              [1, 3, 2]])}
    arguments.update(change)
    with pytest.raises(ParameterError):
        rendering.render_figure(**arguments)


def test_png_gets_ordinary_file_permissions(tmp_path):
    import os
    vertices, faces = shapes.sphere(0.04, subdivisions=1)
    path = rendering.render_png(tmp_path / 'p.png', vertices, faces)
    mask = os.umask(0)
    os.umask(mask)
    assert (path.stat().st_mode & 0o777) == (0o666 & ~mask)


def test_region_borders_lie_on_the_box_edges(box_regions):
    vertices, faces, labels, _ = box_regions
    view = np.array([0.5, -0.7, 0.5])
    segments = rendering._region_boundaries(vertices, faces, labels, view)
    points = segments.reshape(-1, 3)
    half = np.array([0.03, 0.04, 0.06])
    centred = points - np.array([0.0, 0.0, 0.06])
    on_face = np.isclose(np.abs(centred), half)
    assert np.all(on_face.sum(axis=1) >= 2)  # every end point on an edge of the box
    # Only edges with a face towards the viewer: none on the hidden corner (-x, +y, -z) edges.
    middles = segments.mean(axis=1) - np.array([0.0, 0.0, 0.06])
    hidden = np.isclose(middles[:, 0], -0.03) & np.isclose(middles[:, 1], 0.04)
    assert not hidden.any()
    # All 9 visible edges of the box are there: total length of the segments.
    length = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1).sum()
    assert length == pytest.approx(3 * 0.06 + 3 * 0.08 + 3 * 0.12, rel=1e-9)


def test_twin_grasps_share_one_outline_and_label(box_regions, gripper):
    vertices, faces, labels, types = box_regions
    first = _grasp(1, 0.06, 0.05)
    turned = dict(first, rank=2)  # 180 degrees about the approach axis: x and y flip
    turned['rotation'] = first['rotation'] @ np.diag([-1.0, -1.0, 1.0])
    other = _grasp(3, 0.02, 0.04)
    figure = rendering.render_figure(vertices, faces, face_labels=labels, region_types=types,
                                     grasps=[first, turned, other], gripper=gripper)
    texts = [t.get_text() for t in figure.axes[0].texts]
    assert sorted(texts) == ['#1/2 0.05', '#3 0.04']
    rows = [t.get_text() for t in figure.texts if t.get_text().startswith('#')]
    assert len(rows) == 3 and rows[1].endswith('(=#1)')
