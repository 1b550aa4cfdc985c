"""
Benchmark the wall time of ``quadgrasp`` commands in fresh processes (start-up included).

Each command runs as a new process (``python -m quadgrasp_ros.cli ...`` with the tree as the
working directory, so that tree's code runs), timed with ``time.perf_counter`` around
``subprocess.run``; the table gives the median of ``--runs`` processes per command and tree.
With several ``--tree`` options the trees run in turn within every round, so that they share
the machine's load. The numba kernels must be compiled once per tree beforehand
(``python -m quadgrasp_core.warmup`` in it), as set-up does.

Commands: ``--help``, ``objects``, ``plan`` of a 16k-face OBJ scan and of the same mesh as a
binary PLY (written to a temporary directory with trimesh). Reference rows tell the state of
the machine during the run and the floor of a plan: the interpreter's start (``python -c
pass``), ``python -c "import numpy"``, and the imports every plan needs (numpy, scipy.spatial
and trimesh, which the core is built on, then numba for the kernels), the same in every
tree.

Usage: ``python bench/bench_cli_startup.py [--tree LABEL=PATH]... [--runs N] [--mesh OBJ]``.
"""

import argparse
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import trimesh

REPO = pathlib.Path(__file__).resolve().parents[1]
DEFAULT_MESH = pathlib.Path(os.environ.get(
    'QUADGRASP_SHARED_MESHES', REPO.parent / 'shared' / 'meshes')) / 'ycb_apple.obj'


def machine_line():
    """Return one line naming the machine, the interpreter and the load."""
    load = ', '.join(f'{x:.1f}' for x in os.getloadavg())
    return (f'{platform.machine()}, {os.cpu_count()} cpus, Python {platform.python_version()}, '
            f'load average {load}')


def ply_copy(mesh, directory):
    """Write ``mesh`` as a binary PLY in ``directory`` (trimesh) and return its path."""
    loaded = trimesh.load(str(mesh), force='mesh', process=False)
    path = pathlib.Path(directory) / f'{mesh.stem}.ply'
    loaded.export(str(path))
    return path, len(loaded.faces)


def run_once(tree, arguments):
    """Return the wall seconds of one fresh process (``quadgrasp``, ``python -c``) in ``tree``."""
    command = [sys.executable] + (arguments if arguments[0] == '-c' else
                                  ['-m', 'quadgrasp_ros.cli'] + arguments)
    start = time.perf_counter()
    done = subprocess.run(command, cwd=tree, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
    seconds = time.perf_counter() - start
    if done.returncode not in (0, 3):
        raise SystemExit(f'{" ".join(arguments)} in {tree} failed ({done.returncode}): '
                         f'{done.stderr.strip()}')
    return seconds


def main():
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--tree', action='append', default=None, metavar='LABEL=PATH',
                        help='source tree to run (repeatable; default: this one)')
    parser.add_argument('--runs', type=int, default=5, help='fresh processes per command')
    parser.add_argument('--mesh', type=pathlib.Path, default=DEFAULT_MESH,
                        help='OBJ scan for the plan rows (default: ycb_apple of the shared '
                        'meshes)')
    args = parser.parse_args()
    trees = [(entry.split('=', 1) if '=' in entry else (entry, entry))
             for entry in (args.tree or [f'this={REPO}'])]
    with tempfile.TemporaryDirectory() as directory:
        ply, faces = ply_copy(args.mesh, directory)
        commands = [('--help', ['--help']), ('objects', ['objects']),
                    (f'plan {args.mesh.name} ({faces} faces)', ['plan', str(args.mesh)]),
                    (f'plan {ply.name} (binary PLY)', ['plan', str(ply)]),
                    ('reference: python -c pass', ['-c', 'pass']),
                    ('reference: python -c "import numpy"', ['-c', 'import numpy']),
                    ('reference: import numpy, scipy.spatial, trimesh',
                     ['-c', 'import numpy, scipy.spatial, trimesh']),
                    ('reference: the same and numba',
                     ['-c', 'import numpy, scipy.spatial, trimesh, numba'])]
        times = {(label, name): [] for label, _ in trees for name, _ in commands}
        for label, tree in trees:  # one untimed run each: file caches, not kernels
            for name, arguments in commands:
                run_once(tree, arguments)
        for _ in range(args.runs):
            for name, arguments in commands:
                for label, tree in trees:
                    times[(label, name)].append(run_once(tree, arguments))
    print(machine_line())
    print(f'wall seconds of a fresh process, median of {args.runs} '
          f'(python -m quadgrasp_ros.cli, numba kernels cached)')
    width = max(len(name) for name, _ in commands) + 2
    print(f'{"command":<{width}s}' + ''.join(f'{label:>12s}' for label, _ in trees))
    for name, _ in commands:
        print(f'{name:<{width}s}' + ''.join(
            f'{statistics.median(times[(label, name)]):>12.3f}' for label, _ in trees))
    return 0


if __name__ == '__main__':
    sys.exit(main())
