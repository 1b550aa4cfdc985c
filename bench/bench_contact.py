"""
Benchmark the contact model and the quality metrics (prints a table; never run by the tests).

Usage: ``python bench/bench_contact.py [mesh.obj]`` from the repository root. Without a mesh the
YCB master chef can of ``../shared/meshes`` is used when present, else an icosphere.

Ratios are taken against a baseline measured in the same process:

- mesh patches: embree rays versus trimesh's pure-python intersector (per ray),
- analytic patches: clipped (numerical) versus closed form,
- L-infinity epsilon: the polar halfspace intersection versus the explicit Minkowski-sum hull,
- L1 epsilon: for the default and finer linearisations of the friction ellipsoid.
"""

import os
import pathlib
import platform
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from quadgrasp_core.geometry.rays import RayScene  # noqa: E402
from quadgrasp_core.mechanics import contact, quality, wrenches  # noqa: E402
import trimesh  # noqa: E402,I100

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])
PAD = (0.022, 0.035)
DEPTH = 0.002
STIFFNESS = 2.5e8


def _median_time(fn, repeat=7):
    """Return the median wall time of ``fn()`` in seconds."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def _load_mesh(argv):
    """Return (name, trimesh) of the benchmark mesh."""
    if len(argv) > 1:
        path = pathlib.Path(argv[1])
    else:
        path = (pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'meshes'
                / 'ycb_master_chef_can.obj')
    if path.is_file():
        return path.name, trimesh.load(str(path), process=False, force='mesh')
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    return 'icosphere(r=0.05, 20480 faces)', sphere


def _pads_on(mesh, count, rng):
    """Return pad centres, normals and x axes facing random surface points from outside."""
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=int(rng.integers(1 << 30)))
    normals = -mesh.face_normals[faces]
    centres = points - 0.001 * normals
    xs = np.cross(normals, np.where(np.abs(normals[:, 2:3]) < 0.9, Z, X))
    return centres, normals, xs


def main(argv):
    """Run the benchmarks and print the table."""
    rng = np.random.default_rng(0)
    name, mesh = _load_mesh(argv)
    print(f'machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, '
          f'load average {os.getloadavg()[0]:.2f}, python {platform.python_version()}')
    print(f'mesh: {name}, {len(mesh.faces)} faces\n')
    rows = []

    start = time.perf_counter()
    fast = contact.MeshContact(RayScene(mesh.vertices, mesh.faces))
    build = time.perf_counter() - start
    slow = contact.MeshContact(RayScene(mesh.vertices, mesh.faces, use_embree=False))
    rows.append(('MeshContact build (embree)', f'{build * 1e3:.1f} ms', ''))
    centres, normals, xs = _pads_on(mesh, 200, rng)
    res = contact.DEFAULT_MESH_RESOLUTION
    t_fast = _median_time(lambda: fast.patches(centres, normals, xs, PAD, DEPTH, STIFFNESS))
    t_slow = _median_time(lambda: slow.patches(centres[:2], normals[:2], xs[:2], PAD, DEPTH,
                                               STIFFNESS), repeat=3) * 100.0
    rays = 200 * res[0] * res[1]
    rows.append((f'mesh patches, 200 pads x {res[0]}x{res[1]} rays (embree)',
                 f'{t_fast * 1e3:.1f} ms ({t_fast / 200 * 1e3:.2f} ms/pad, '
                 f'{rays / t_fast / 1e6:.2f} Mray/s incl. integration)', 'baseline'))
    rows.append(('mesh patches, trimesh fallback (extrapolated from 2 pads)',
                 f'{t_slow * 1e3:.0f} ms', f'{t_slow / t_fast:.0f}x slower'))

    args = (X, Z, [0, -0.03, 0], Y, [0, -0.03, 0], X, (0.04, 0.05), DEPTH, STIFFNESS)
    t_closed = _median_time(lambda: contact.analytic_patch(1 / 0.03, 1 / 0.03, *args), 50)
    args_c = (X, Z, [0, -0.08, 0], Y, [0, -0.08, 0], X, PAD, DEPTH, STIFFNESS)
    t_clip = _median_time(lambda: contact.analytic_patch(1 / 0.08, 1 / 0.128, *args_c), 50)
    rows.append(('analytic patch, closed form (ellipse)', f'{t_closed * 1e6:.0f} us',
                 'baseline'))
    rows.append(('analytic patch, clipped (numerical)', f'{t_clip * 1e6:.0f} us',
                 f'{t_clip / t_closed:.1f}x'))

    points = np.array([[0.001, -0.03, 0.002], [0.0, 0.03, 0.0]])
    cnormals = np.array([[0.02, 1.0, 0.0], [0.0, -1.0, 0.01]])
    cnormals /= np.linalg.norm(cnormals, axis=1)[:, None]
    for edges, levels in ((8, 1), (8, 3), (16, 1)):
        w = wrenches.soft_finger_wrenches(points, cnormals, [0.005, 0.006], 0.5, 0.05, edges,
                                          np.zeros(3), torsion_levels=levels, tangents=X)
        per = wrenches.wrenches_per_contact(edges, levels)
        slices = wrenches.contact_slices(2, per)
        sets = [w[s] for s in slices]
        t_l1 = _median_time(lambda: quality.epsilon_l1(w, slices))
        t_polar = _median_time(lambda: quality.epsilon_linf(w, slices))
        label = f'{edges} edges x {levels} level(s): {per} wrenches/contact'
        rows.append((f'epsilon_l1, {label}', f'{t_l1 * 1e3:.2f} ms', ''))
        if (per + 1) ** 2 <= 400:
            t_mink = _median_time(lambda: quality._epsilon_linf_minkowski(sets), 3)
            rows.append((f'epsilon_linf polar, {label}', f'{t_polar * 1e3:.2f} ms',
                         f'{t_mink / t_polar:.1f}x faster than Minkowski hull '
                         f'({t_mink * 1e3:.1f} ms)'))
        else:
            rows.append((f'epsilon_linf polar, {label}', f'{t_polar * 1e3:.2f} ms', ''))

    width = max(len(r[0]) for r in rows)
    for label, value, note in rows:
        print(f'{label:<{width}}  {value:<48} {note}')


if __name__ == '__main__':
    main(sys.argv)
