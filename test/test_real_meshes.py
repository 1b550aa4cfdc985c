"""Decomposition of the real meshes in ../shared/meshes (skipped when they are absent)."""

import json

import numpy as np
import pytest
from quadgrasp_core.decomposition import decompose
from quadgrasp_core.decomposition.surfaces import SurfaceType
import trimesh


def _load(directory, name):
    mesh = trimesh.load(directory / f'{name}.obj', process=False, force='mesh')
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _names(directory):
    return [e['name'] for e in json.loads((directory / 'meshes.json').read_text())]


def test_every_real_mesh_decomposes(shared_meshes_dir):
    for name in _names(shared_meshes_dir):
        if name == 'bunny_genesis':
            continue  # 85k faces: covered by the benchmark, keep the test lean
        v, f = _load(shared_meshes_dir, name)
        dec = decompose(v, f)
        labels = dec.face_labels
        assert len(labels) == len(dec.mesh.faces)
        counts = np.bincount(labels, minlength=len(dec.regions))
        assert np.array_equal(counts, [r.face_count for r in dec.regions]), name
        assert sum(r.area for r in dec.regions) == pytest.approx(dec.mesh.area, rel=1e-9)
        for r in dec.regions:
            assert np.all(np.isfinite(r.coefficients)), name
            assert np.all(np.isfinite(r.center)), name
            assert np.isfinite(r.fit_error), name


def _can_cylinder(dec):
    cyl = [r for r in dec.regions if r.surface_type == SurfaceType.ELLIPTIC_CYLINDER]
    assert cyl, 'no elliptic cylinder found'
    return max(cyl, key=lambda r: r.area)


def _radius_from_vertices(dec, region):
    """Median distance of the region's vertices to the fitted axis (independent of uvw)."""
    idx = np.unique(dec.mesh.faces[region.face_indices])
    p = dec.mesh.vertices[idx] - region.center
    axis = region.rotation[:, 2]
    radial = p - np.outer(p @ axis, axis)
    return float(np.median(np.linalg.norm(radial, axis=1)))


@pytest.mark.parametrize('name, radius', [
    ('can_robosuite', 0.025),
    ('ycb_master_chef_can', None),
    ('ycb_tomato_soup_can', None),
])
def test_can_cylinders(shared_meshes_dir, name, radius):
    v, f = _load(shared_meshes_dir, name)
    dec = decompose(v, f)
    cyl = _can_cylinder(dec)
    fitted = float(np.mean(cyl.semi_axes[:2]))
    if radius is None:
        radius = _radius_from_vertices(dec, cyl)
        # the side covers most of the can's height
        extent = np.ptp(dec.mesh.vertices @ cyl.rotation[:, 2])
        assert cyl.length > 0.5 * extent
    assert fitted == pytest.approx(radius, rel=0.02)
    assert cyl.convex
