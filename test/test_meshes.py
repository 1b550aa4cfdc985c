"""Tests of mesh intake (quadgrasp_core.decomposition.meshes)."""

import numpy as np
import pytest
from quadgrasp_core.decomposition.meshes import clean_mesh, validated_mesh_arrays
from quadgrasp_core.errors import MeshError
import trimesh


def _box():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    return np.asarray(box.vertices, dtype=np.float64), np.asarray(box.faces, dtype=np.int64)


def test_clean_box_is_unchanged_and_outward():
    v, f = _box()
    mesh = clean_mesh(v, f)
    assert len(mesh.faces) == 12
    assert mesh.report.dropped_faces == 0
    assert mesh.report.components == 1
    assert mesh.report.flipped_components == 0
    assert mesh.report.boundary_edges == 0
    # outward: normals point away from the centre, signed volume = box volume
    cent = mesh.vertices[mesh.faces].mean(axis=1)
    assert np.all(np.einsum('ij,ij->i', mesh.face_normals, cent) > 0)
    assert mesh.area == pytest.approx(2 * (0.1 * 0.2 + 0.2 * 0.3 + 0.1 * 0.3))
    assert mesh.scale == pytest.approx(np.sqrt(0.01 + 0.04 + 0.09))
    assert len(mesh.face_adjacency) == 18


def test_duplicates_degenerate_and_unreferenced_are_reported():
    v, f = _box()
    # split every face onto its own copy of the vertices (UV seams), add junk
    v_split = v[f.ravel()]
    f_split = np.arange(len(v_split)).reshape(-1, 3)
    v_all = np.vstack([v_split, [[5.0, 5.0, 5.0]]])       # unreferenced far vertex
    f_all = np.vstack([f_split, f_split[:2],               # two duplicate faces
                       [[0, 0, 1]],                        # collapsed
                       [[0, 1, 1]]])                       # collapsed after index check
    mesh = clean_mesh(v_all, f_all)
    r = mesh.report
    assert len(mesh.vertices) == 8
    assert len(mesh.faces) == 12
    assert r.merged_vertices == len(v_split) - 8
    assert r.unreferenced_vertices == 1
    assert r.duplicate_faces == 2
    assert r.collapsed_faces == 2
    assert np.array_equal(np.sort(mesh.source_faces), np.arange(12))
    assert mesh.scale == pytest.approx(np.sqrt(0.14))  # the far vertex does not count


def test_zero_area_face_dropped():
    v, f = _box()
    # a collinear triangle: three distinct vertices on one line
    v2 = np.vstack([v, [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0]]])
    f2 = np.vstack([f, [[8, 9, 10]]])
    mesh = clean_mesh(v2, f2)
    assert mesh.report.zero_area_faces == 1
    assert len(mesh.faces) == 12


def test_inward_component_is_flipped_per_component():
    v, f = _box()
    # second shell far away, inside out
    v2 = np.vstack([v, v + [1.0, 0.0, 0.0]])
    f2 = np.vstack([f, f[:, ::-1] + len(v)])
    mesh = clean_mesh(v2, f2)
    assert mesh.report.components == 2
    assert mesh.report.flipped_components == 1
    cent = mesh.vertices[mesh.faces].mean(axis=1)
    shell_centre = np.where((cent[:, 0] > 0.5)[:, None], [1.0, 0, 0], [0.0, 0, 0])
    assert np.all(np.einsum('ij,ij->i', mesh.face_normals, cent - shell_centre) > 0)


def test_open_mesh_and_nonmanifold_edge_are_tolerated():
    v, f = _box()
    f_open = f[:-1]
    mesh = clean_mesh(v, f_open)
    assert mesh.report.boundary_edges == 3
    # a fin: a third face on an existing edge
    a, b = f[0, 0], f[0, 1]
    v3 = np.vstack([v, [[0.3, 0.3, 0.3]]])
    f3 = np.vstack([f, [[a, b, 8]]])
    mesh = clean_mesh(v3, f3)
    assert mesh.report.nonmanifold_edges == 1


@pytest.mark.parametrize('vertices, faces, words', [
    (np.zeros((0, 3)), np.zeros((0, 3), dtype=int), 'no triangles'),
    (np.zeros((5, 3)), np.zeros((0, 3), dtype=int), r'no triangles \(5 vertices'),
    (np.zeros((0, 3)), np.array([[0, 1, 2]] * 4), 'no vertices'),
    (np.zeros((4, 2)), np.zeros((2, 3), dtype=int), r'shape \(n, 3\)'),
    (np.zeros((4, 3)), np.zeros((2, 4), dtype=int), r'shape \(m, 3\)'),
    (np.eye(3), np.array([[0, 1, 3]]), 'out of range'),
    (np.eye(3), np.array([[0, 1, -1]]), 'out of range'),
    (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]]), 'non-finite'),
    (np.array([[0, 0, 0], [1, 0, 0], [np.inf, 1, 0]]), np.array([[0, 1, 2]]), 'non-finite'),
    (np.eye(3), np.array([[0.5, 1, 2]]), 'integers'),
    (np.eye(3), np.array([[0, 1, 2]]), 'at least 4'),
    (np.zeros((3, 3)), np.array([[0, 1, 2]] * 5), 'zero size'),
    (np.eye(3) * 1e306, np.array([[0, 1, 2]] * 4), 'too large'),
    (np.eye(3) * 1e-170, np.array([[0, 1, 2]] * 4), 'too small'),
    (np.eye(3), np.array([[0, 1, 2 ** 63 + 5]] * 4, dtype=np.uint64),
     r'out of range.*\[0, 1, 9223372036854775813\]'),
    (np.eye(3), np.array([[0.0, 1.0, 1e30]] * 4), r'out of range.*1e\+30'),
])
def test_bad_meshes_raise_mesh_error(vertices, faces, words):
    with pytest.raises(MeshError, match=words):
        clean_mesh(vertices, faces)


def test_nan_in_unused_vertex_is_ignored():
    v, f = _box()
    v2 = np.vstack([v, [[np.nan, 0.0, 0.0]]])
    mesh = clean_mesh(v2, f)
    assert mesh.report.unreferenced_vertices == 1
    assert np.all(np.isfinite(mesh.vertices))


def test_validated_mesh_arrays_converts_and_names_the_bad_element():
    v, f = _box()
    got_v, got_f = validated_mesh_arrays(v.tolist(), f.astype(np.float32))
    assert got_v.dtype == np.float64 and got_f.dtype == np.int64
    np.testing.assert_array_equal(got_v, v)
    np.testing.assert_array_equal(got_f, f)
    bad = f.copy()
    bad[5, 1] = 8
    with pytest.raises(MeshError, match=r'1 triangles .*triangle 5 = \[\d+, 8, \d+\]'):
        validated_mesh_arrays(v, bad)
    v_nan = np.vstack([v, [[np.nan, 0.0, 0.0]]])
    validated_mesh_arrays(v_nan, f)  # unused: accepted (dropped at intake)
    with pytest.raises(MeshError, match='1 mesh vertices have NaN or infinite.*vertex 8'):
        validated_mesh_arrays(v_nan, f, all_vertices_finite=True)
    with pytest.raises(MeshError, match='no triangles'):
        validated_mesh_arrays(v, np.zeros((0, 3), dtype=int))


def _edge_structure_by_unique(faces, n_vertices):
    """Return _edge_structure's answers by sorting edge keys and np.unique (the old code)."""
    a = faces[:, [0, 1, 2]].ravel()
    b = faces[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * np.int64(n_vertices) + np.maximum(a, b)
    order = np.argsort(key, kind='stable')
    ks = key[order]
    face_of = order // 3
    start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[start, len(ks)])
    same = ks[1:] == ks[:-1]
    pairs = np.sort(np.stack([face_of[:-1][same], face_of[1:][same]], axis=1), axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    m = np.int64(len(faces))
    keys = np.unique(pairs[:, 0] * m + pairs[:, 1])
    fw = (a < b)[order]
    two = start[counts == 2]
    return (np.stack([keys // m, keys % m], axis=1), int((counts == 1).sum()),
            int((counts > 2).sum()), int((fw[two] == fw[two + 1]).sum()))


def _messy_faces(rng, n_vertices, n_faces):
    """Return random triangles with repeated, flipped and fan faces (a vertex of valence 60)."""
    f = rng.integers(0, n_vertices, size=(n_faces, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    fan = np.stack([np.zeros(60, np.int64), np.arange(1, 61), np.r_[np.arange(2, 61), 1]], 1)
    return np.concatenate([f, f[:15], f[15:30, ::-1], fan % n_vertices, fan[:5]])


@pytest.mark.parametrize('seed', range(5))
def test_stable_order_is_a_stable_argsort(seed):
    from quadgrasp_core.decomposition.meshes import _stable_order
    rng = np.random.default_rng(seed)
    n_major = [1, 3, 50, 400, 7][seed]
    major = rng.integers(0, n_major, size=2000)
    minor = rng.integers(0, [1, 5, 40, 1000, 3][seed], size=2000)
    ref = np.argsort(major * np.int64(10 ** 6) + minor, kind='stable')
    assert np.array_equal(_stable_order(major, minor, n_major), ref)


@pytest.mark.parametrize('seed', range(4))
def test_edge_structure_matches_sorted_unique_keys(seed):
    from quadgrasp_core.decomposition.meshes import _edge_structure
    rng = np.random.default_rng(seed)
    n = [12, 80, 300, 70][seed]
    faces = _messy_faces(rng, n, [40, 300, 900, 2000][seed])
    got = _edge_structure(faces, n)
    ref = _edge_structure_by_unique(faces, n)
    assert np.array_equal(got[0], ref[0]) and got[1:] == ref[1:]


def test_duplicate_faces_are_the_later_copies():
    rng = np.random.default_rng(7)
    v = rng.normal(size=(70, 3))
    f = _messy_faces(rng, 70, 400)
    mesh = clean_mesh(v, f)
    sorted_f = np.ascontiguousarray(np.sort(f, axis=1))
    _, first = np.unique(sorted_f.view(np.dtype((np.void, 24))).ravel(), return_index=True)
    assert mesh.report.duplicate_faces == len(f) - len(first)
    assert np.array_equal(np.sort(mesh.source_faces), np.sort(first))
