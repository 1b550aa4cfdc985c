#!/usr/bin/env python3
"""
Benchmark the quadric decomposition: faces per second per stage, peak memory, references.

Run from the repository root: ``python bench/bench_decomposition.py [--quick]``.

Prints, for the real meshes of ../shared/meshes and synthetic 20k / 200k-face meshes (a noisy
ellipsoid and a torus, which is not a quadric so merges are never free):

- the first call of the process separately (numba compile or cache load);
- faces per second of each stage and end to end (best of 3 runs, one thread);
- peak resident memory added by one decomposition, bytes per face, measured in a fresh
  process after a warm-up (VmHWM after resetting it through /proc/self/clear_refs; Linux);
- ratio (a): a plain implementation that solves one ``scipy.linalg.eigh`` per candidate merge
  (Python heap, same cost function), on the meshes small enough for it;
- ratio (b): CGAL's Efficient RANSAC (``cgal`` wheel: planes, spheres, cylinders, cones, tori)
  on 50k points sampled from the same mesh.
"""

import argparse
import heapq
import json
import os
import pathlib
import platform
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from quadgrasp_core.decomposition import decompose, normalised_frame  # noqa: E402
from quadgrasp_core.decomposition import fitting  # noqa: E402
from quadgrasp_core.decomposition.meshes import clean_mesh  # noqa: E402
from quadgrasp_core.decomposition.moments import face_moments  # noqa: E402
import trimesh  # noqa: E402

SHARED = pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'meshes'


def machine():
    cpu = platform.processor()
    try:
        for line in open('/proc/cpuinfo'):
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    import numba
    return (f'{cpu}; {os.cpu_count()} cores; Python {platform.python_version()}; '
            f'numpy {np.__version__}; numba {numba.__version__}; NUMBA_NUM_THREADS='
            f'{os.environ.get("NUMBA_NUM_THREADS", "default")} (the loop is serial)')


def _status_kb(key):
    try:
        for line in open('/proc/self/status'):
            if line.startswith(key):
                return int(line.split()[1])
    except OSError:
        return None
    return None


_CHILD = """
import sys
import numpy as np
sys.path.insert(0, sys.argv[2])
from quadgrasp_core.decomposition import decompose
import trimesh
tiny = trimesh.creation.icosphere(subdivisions=1)
decompose(tiny.vertices, tiny.faces)
data = np.load(sys.argv[1])
v, f = data['v'], data['f']
def kb(key):
    for line in open('/proc/self/status'):
        if line.startswith(key):
            return int(line.split()[1])
open('/proc/self/clear_refs', 'w').write('5')
base = kb('VmRSS:')
decompose(v, f)
print((kb('VmHWM:') - base) * 1024)
"""


def peak_bytes(vertices, faces):
    """Return the peak RSS one decomposition adds, in a fresh process (bytes, or None)."""
    import subprocess
    import tempfile
    if not os.path.exists('/proc/self/clear_refs'):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'mesh.npz')
        np.savez(path, v=vertices, f=faces)
        root = str(pathlib.Path(__file__).resolve().parents[1])
        try:
            out = subprocess.run([sys.executable, '-c', _CHILD, path, root], check=True,
                                 capture_output=True, text=True, timeout=600)
            return int(out.stdout.strip().splitlines()[-1])
        except (subprocess.SubprocessError, ValueError, OSError):
            return None


# ------------------------------------------------------------------------------------------
# reference (a): plain greedy with one scipy.linalg.eigh per candidate merge


def _ref_cost(mom_a, mom_b, n_faces):
    """Return the merge cost of decomposition.clustering, computed with scipy.linalg.eigh."""
    mom = mom_a + mom_b
    g = np.zeros(3)
    s = fitting.nb_local_frame(mom, g)
    loc = []
    for x in (mom, mom_a, mom_b):
        out = np.zeros(35)
        fitting.nb_shift_moments(x, g, s, out)
        loc.append(out)
    pf = fitting.plane_fit(loc[0])
    ra = fitting.nb_plane_residual(loc[1], pf.normal, pf.point)
    rb = fitting.nb_plane_residual(loc[2], pf.normal, pf.point)
    cost = max(ra, rb)
    if n_faces < 3:
        return cost * s * s   # same exact shortcut as quadgrasp_core.decomposition.clustering
    q = fitting.taubin_fit(loc[0])      # scipy.linalg.eigh of the 9x9 pencil
    if np.isfinite(q.error):
        qa = fitting.nb_quadric_residual(loc[1], q.coefficients)
        qb = fitting.nb_quadric_residual(loc[2], q.coefficients)
        cost = min(cost, max(qa, qb))
    return cost * s * s


def reference_eigh(mesh, tolerance):
    """Run the plain Python/scipy greedy clustering; return (seconds, regions, solves)."""
    t0 = time.perf_counter()
    origin, scale = normalised_frame(mesh)
    mom = list(face_moments(mesh.vertices, mesh.faces, origin, scale))
    nbrs = [set() for _ in range(len(mom))]
    for a, b in mesh.face_adjacency:
        nbrs[a].add(int(b))
        nbrs[b].add(int(a))
    alive = [True] * len(mom)
    nf = [1] * len(mom)
    version = [0] * len(mom)
    heap = []
    solves = 0
    thr = tolerance * tolerance
    for a, b in mesh.face_adjacency:
        heap.append((_ref_cost(mom[a], mom[b], 2), int(a), int(b), 0, 0))
        solves += 1
    heapq.heapify(heap)
    regions = len(mom)
    while heap:
        c, a, b, va, vb = heapq.heappop(heap)
        if not (alive[a] and alive[b]) or version[a] != va or version[b] != vb:
            continue
        if c > thr:
            break
        mom[a] = mom[a] + mom[b]
        nf[a] += nf[b]
        alive[b] = False
        version[a] += 1
        regions -= 1
        for o in nbrs[b]:
            if o != a:
                nbrs[o].discard(b)
                nbrs[o].add(a)
                nbrs[a].add(o)
        nbrs[a].discard(b)
        nbrs[b] = set()
        for o in sorted(nbrs[a]):
            c = _ref_cost(mom[a], mom[o], nf[a] + nf[o])
            heapq.heappush(heap, (c, a, o, version[a], version[o]))
            solves += 1
    return time.perf_counter() - t0, regions, solves


# ------------------------------------------------------------------------------------------
# reference (b): CGAL Efficient RANSAC on 50k sampled points


def cgal_ransac(vertices, faces, n_points=50000, seed=0):
    try:
        from CGAL.CGAL_Kernel import Point_3, Vector_3
        from CGAL.CGAL_Point_set_3 import Point_set_3
        from CGAL.CGAL_Shape_detection import efficient_RANSAC
    except ImportError as exc:
        return None, f'cgal not importable ({exc}); pip install cgal'
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pts, fidx = trimesh.sample.sample_surface(mesh, n_points, seed=seed)
    nrm = mesh.face_normals[fidx]
    ps = Point_set_3()
    ps.add_normal_map()
    for p, n in zip(pts, nrm):
        ps.insert(Point_3(*map(float, p)), Vector_3(*map(float, n)))
    shape_map = ps.add_int_map('shape')
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    t0 = time.perf_counter()
    shapes = efficient_RANSAC(ps, shape_map, min_points=max(50, n_points // 500),
                              epsilon=0.004 * diag, cluster_epsilon=0.02 * diag,
                              normal_threshold=0.9, probability=0.05, planes=True,
                              spheres=True, cylinders=True, cones=True, tori=True)
    dt = time.perf_counter() - t0
    return dt, f'{len(shapes)} shapes'


# ------------------------------------------------------------------------------------------


def synthetic():
    rng = np.random.default_rng(0)
    out = []
    for subdiv, label in ((5, '20k'), (7, '330k')):
        s = trimesh.creation.icosphere(subdivisions=subdiv)
        v = s.vertices * [0.06, 0.04, 0.03]
        v = v + rng.normal(scale=2e-5, size=v.shape)
        out.append((f'noisy_ellipsoid_{label}', v, np.asarray(s.faces)))
    for maj, mnr, label in ((100, 100, '20k'), (320, 320, '205k')):
        t = trimesh.creation.torus(0.04, 0.012, major_sections=maj, minor_sections=mnr)
        out.append((f'torus_{label}', np.asarray(t.vertices), np.asarray(t.faces)))
    return out


def real_meshes():
    out = []
    if not (SHARED / 'meshes.json').is_file():
        return out
    for e in json.loads((SHARED / 'meshes.json').read_text()):
        m = trimesh.load(SHARED / e['file'], process=False, force='mesh')
        out.append((e['name'], np.asarray(m.vertices), np.asarray(m.faces)))
    return out


def cold_compile():
    """Return the seconds of a first decomposition in a fresh process with no numba cache."""
    import subprocess
    import tempfile
    code = ('import sys, time; sys.path.insert(0, sys.argv[1]); t = time.perf_counter(); '
            'from quadgrasp_core.decomposition import decompose; import trimesh; '
            's = trimesh.creation.icosphere(subdivisions=1); decompose(s.vertices, s.faces); '
            'print(time.perf_counter() - t)')
    root = str(pathlib.Path(__file__).resolve().parents[1])
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        try:
            out = subprocess.run([sys.executable, '-c', code, root], env=env, check=True,
                                 capture_output=True, text=True, timeout=600)
            return float(out.stdout.strip().splitlines()[-1])
        except (subprocess.SubprocessError, ValueError, OSError):
            return float('nan')


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--quick', action='store_true', help='skip the 200k meshes and refs')
    parser.add_argument('--ref-max-faces', type=int, default=5000,
                        help='largest mesh the scipy.linalg.eigh reference runs on')
    args = parser.parse_args()
    print(f'machine: {machine()}')
    tiny = trimesh.creation.icosphere(subdivisions=1)
    t0 = time.perf_counter()
    decompose(tiny.vertices, tiny.faces)
    print(f'first call (numba cache load, 80 faces): {time.perf_counter() - t0:.3f} s')
    print(f'first call with an empty numba cache (compile, fresh process): {cold_compile():.2f} s')
    cases = real_meshes() + synthetic()
    if args.quick:
        cases = [c for c in cases if len(c[2]) < 100000]
    head = (f'{"mesh":26s} {"faces":>7s} {"regions":>7s} {"intake":>9s} {"moments":>9s} '
            f'{"cluster":>9s} {"fitting":>9s} {"total":>9s} {"s":>7s} {"B/face":>7s} '
            f'{"solves/f":>8s} {"(a)eigh":>8s} {"(b)cgal":>8s}')
    print('faces per second per stage (best of 3), peak memory, ratios reference / ours')
    print(head)
    totals = []
    for name, v, f in cases:
        best = None
        for _ in range(3):
            dec = decompose(v, f)
            if best is None or dec.timings['total'] < best.timings['total']:
                best = dec
        peak = peak_bytes(v, f)
        m = len(best.mesh.faces)
        rate = {k: (m / t if t > 0 else float('inf')) for k, t in best.timings.items()}
        ra = rb = '-'
        if not args.quick and m <= args.ref_max_faces:
            t_ref, _, _ = reference_eigh(clean_mesh(v, f), best.params.fit_tolerance)
            ra = f'{t_ref / best.timings["clustering"]:.0f}x'
        if not args.quick and m <= 20000:
            t_cgal, note = cgal_ransac(v, f)
            rb = f'{t_cgal / best.timings["total"]:.2f}x' if t_cgal is not None else 'n/a'
        totals.append((name, m, best.timings['total']))
        print(f'{name:26s} {m:7d} {len(best.regions):7d} {rate["intake"]:9.0f} '
              f'{rate["moments"]:9.0f} {rate["clustering"]:9.0f} {rate["fitting"]:9.0f} '
              f'{rate["total"]:9.0f} {best.timings["total"]:7.3f} '
              f'{(peak / m if peak is not None else float("nan")):7.0f} '
              f'{best.hierarchy.solves / m:8.2f} {ra:>8s} {rb:>8s}', flush=True)
    n = sum(t[1] for t in totals)
    s = sum(t[2] for t in totals)
    print(f'all meshes: {n} faces in {s:.2f} s = {n / s:.0f} faces/s end to end')
    print('(a) = plain Python greedy, one scipy.linalg.eigh per candidate merge, clustering '
          'stage only; (b) = CGAL Efficient RANSAC on 50k sampled points vs our whole '
          'decomposition of the mesh')


if __name__ == '__main__':
    main()
