"""Tests that a region never wraps both sides of a thin plate (clustering's plate test)."""

import numpy as np
from quadgrasp_core.decomposition import decompose, DecompositionParams, normalised_frame
from quadgrasp_core.decomposition.clustering import greedy_clustering
from quadgrasp_core.decomposition.meshes import clean_mesh
from quadgrasp_core.decomposition.moments import face_moments
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.presentation import shapes
import trimesh


def _lens(a=0.04, b=0.025, c=0.003, subdivisions=4):
    """Return a thin lens (flat ellipsoid, 6 mm thick): both faces of a blade and its rim."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return s.vertices * [a, b, c], np.asarray(s.faces, dtype=np.int64)


def _one_sidedness(mesh, faces):
    """Return |area-weighted mean normal| / area of a face set (1: one side, 0: a wrap)."""
    areas = mesh.face_areas[faces]
    return float(np.linalg.norm((areas[:, None] * mesh.face_normals[faces]).sum(axis=0))
                 / areas.sum())


def _labels(vertices, faces, with_normals):
    mesh = clean_mesh(vertices, faces)
    origin, scale = normalised_frame(mesh)
    params = DecompositionParams()
    normals = mesh.face_normals * mesh.face_areas[:, None] if with_normals else None
    tree = greedy_clustering(face_moments(mesh.vertices, mesh.faces, origin, scale),
                             mesh.face_adjacency, params.ceiling,
                             sweep_at=params.fit_tolerance, face_normals=normals)
    return mesh, tree.cut(params.fit_tolerance)


def test_lens_without_plate_test_is_one_wrapping_region():
    # The failure the plate test prevents: one flat ellipsoid fits both faces of the lens.
    mesh, labels = _labels(*_lens(), with_normals=False)
    assert labels.max() == 0
    assert _one_sidedness(mesh, np.arange(len(mesh.faces))) < 0.05


def test_lens_regions_are_one_sided():
    vertices, faces = _lens()
    dec = decompose(vertices, faces)
    mesh = dec.mesh
    total = mesh.face_areas.sum()
    assert len(dec.regions) >= 2
    large = [r for r in dec.regions if mesh.face_areas[r.face_indices].sum() > 0.05 * total]
    # Two faces of the plate, each its own region (a little of the rim on either).
    assert len(large) >= 2
    for region in large:
        assert _one_sidedness(mesh, region.face_indices) > 0.8
    # Each face of the lens (normal z > 0.9 up or down) lies in regions facing its way.
    for sign in (1.0, -1.0):
        side = np.flatnonzero(sign * mesh.face_normals[:, 2] > 0.9)
        for label in np.unique(dec.face_labels[side]):
            faces_of = np.flatnonzero(dec.face_labels == label)
            mean = (mesh.face_areas[faces_of, None] * mesh.face_normals[faces_of]).sum(axis=0)
            assert sign * mean[2] > 0.0


def test_round_objects_still_one_region():
    # A ball (normals spread evenly), a fat ellipsoid and the side of a closed elliptic tube
    # (every sector of it faces one way) are not plates: each stays one quadric region.
    for vertices, faces in (shapes.sphere(0.03, 4), shapes.ellipsoid(0.05, 0.035, 0.025, 4)):
        dec = decompose(vertices, faces)
        assert len(dec.regions) == 1
        assert dec.regions[0].surface_type == SurfaceType.ELLIPSOID
    dec = decompose(*shapes.elliptic_cylinder(0.03, 0.02, 0.1))
    side = np.flatnonzero(np.abs(dec.mesh.face_normals[:, 2]) < 0.1)
    labels = np.unique(dec.face_labels[side])
    assert len(labels) == 1
    assert dec.regions[int(labels[0])].surface_type == SurfaceType.ELLIPTIC_CYLINDER


def test_scissors_have_no_two_sided_region(shared_meshes_dir):
    # The real blade: no large region with its normals along one line may cover both faces
    # (before the plate test three did: 0.03-0.34 of their area in the mean normal; a flat
    # ellipsoid of 135 x 8 x 2.6 mm wrapped a blade, its normals agreeing to 0.03).
    scan = trimesh.load(shared_meshes_dir / 'ycb_scissors.obj', force='mesh', process=False)
    dec = decompose(np.asarray(scan.vertices), np.asarray(scan.faces))
    mesh = dec.mesh
    for region in dec.regions:
        areas = mesh.face_areas[region.face_indices]
        normals = mesh.face_normals[region.face_indices]
        # largest eigenvalue of the normals' second moment: all along one line when ~ area
        line = np.linalg.eigvalsh((areas[:, None, None] * normals[:, :, None]
                                   * normals[:, None, :]).sum(axis=0))[-1] / areas.sum()
        if line > 0.75 and areas.sum() > 100e-6:
            assert _one_sidedness(mesh, region.face_indices) > 0.6
