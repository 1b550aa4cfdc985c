"""
Benchmark scripts/setup.sh as a new user meets it: a fresh clone, from scratch, then again.

A clone of the tree (``git clone``, the committed state) is made in a temporary folder, with
``shared`` beside it linked to the tree's ``../shared`` when that exists (the interface sources).
Runs, each timed (wall seconds, and the CPU seconds of the set-up's processes, which other work
on the machine inflates less), with the load average before and after:

1. from scratch: a new environment, and empty caches of built interfaces and of uv (pip's
   package sources as the machine has them);
2. nothing changed: ``--noop`` runs (median);
3. a new environment of the same clone, caches filled (the built interfaces copied in).

Prints a Markdown table of the steps the set-up reports (``setup: <step>: ... (N s``).

    python bench/bench_setup.py [--tree REPO] [--ref COMMIT] [--noop 5] [--keep]
"""

import argparse
import os
import pathlib
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

STEP = re.compile(r'^setup: ([^:]+): (.*)\(([0-9.]+) s')


def load_average():
    """Return the 1-minute load average."""
    return os.getloadavg()[0]


def cpu_seconds():
    """Return the user + system seconds of the finished child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_setup(clone, env):
    """Run the set-up once; return (wall s, CPU s, load before, load after, output lines)."""
    before, cpu = load_average(), cpu_seconds()
    start = time.monotonic()
    answer = subprocess.run(['bash', str(clone / 'scripts' / 'setup.sh')], cwd=clone, env=env,
                            stdin=subprocess.DEVNULL, capture_output=True, text=True)
    wall = time.monotonic() - start
    if answer.returncode != 0:
        sys.exit(f'setup.sh failed ({answer.returncode}):\n{answer.stdout}\n{answer.stderr}')
    return wall, cpu_seconds() - cpu, before, load_average(), answer.stdout.splitlines()


def steps(lines):
    """Return [(step, what, seconds)] of the lines that report a duration."""
    found = []
    for line in lines:
        match = STEP.match(line)
        if match:
            found.append((match.group(1), match.group(2).strip().rstrip(';,'),
                          float(match.group(3))))
    return found


def machine():
    """Return one line describing the machine."""
    model = 'unknown CPU'
    cpuinfo = pathlib.Path('/proc/cpuinfo')
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    return f'{os.cpu_count()} cores ({model}), {platform.system()} {platform.release()}'


def main():
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--tree', type=pathlib.Path,
                        default=pathlib.Path(__file__).resolve().parents[1])
    parser.add_argument('--ref', help='commit to check out in the clone (default: HEAD)')
    parser.add_argument('--noop', type=int, default=5, help='runs with nothing to do')
    parser.add_argument('--keep', action='store_true', help='keep the temporary folder')
    args = parser.parse_args()
    root = pathlib.Path(tempfile.mkdtemp(prefix='setup_bench_'))
    clone = root / 'quadgrasp'
    subprocess.run(['git', 'clone', '-q', str(args.tree), str(clone)], check=True)
    if args.ref:
        subprocess.run(['git', '-C', str(clone), 'checkout', '-q', args.ref], check=True)
    shared = (args.tree / '..' / 'shared').resolve()
    if shared.is_dir():
        (root / 'shared').symlink_to(shared)
    env = {key: value for key, value in os.environ.items()
           if not key.startswith('QUADGRASP_') and key not in ('VIRTUAL_ENV', 'PYTHONPATH')}
    env.update(QUADGRASP_CACHE=str(root / 'cache'), UV_CACHE_DIR=str(root / 'uv-cache'))
    commit = subprocess.run(['git', '-C', str(clone), 'rev-parse', '--short', 'HEAD'],
                            check=True, capture_output=True, text=True).stdout.strip()
    try:
        scratch = run_setup(clone, env)
        noops = [run_setup(clone, env) for _ in range(args.noop)]
        shutil.rmtree(clone / '.venv')
        again = run_setup(clone, env)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print(f'Set-up of {commit} on a fresh clone; {machine()}; '
          f'{time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}.\n')
    print('| run | step | seconds |')
    print('|---|---|---|')
    for step, what, seconds in steps(scratch[4]):
        print(f'| from scratch | {step}: {what} | {seconds:.1f} |')
    wall, cpu, before, after, _ = scratch
    print(f'| from scratch | **total** (CPU {cpu:.0f} s; load {before:.1f} -> {after:.1f}) '
          f'| **{wall:.1f}** |')
    walls = [run[0] for run in noops]
    print(f'| nothing changed | total, median of {len(walls)} (min {min(walls):.2f}, '
          f'max {max(walls):.2f}; load {noops[0][2]:.1f}) | **{statistics.median(walls):.2f}** |')
    wall, cpu, before, after, _ = again
    for step, what, seconds in steps(again[4]):
        print(f'| new environment, caches filled | {step}: {what} | {seconds:.1f} |')
    print(f'| new environment, caches filled | **total** (CPU {cpu:.0f} s; load {before:.1f} '
          f'-> {after:.1f}) | **{wall:.1f}** |')


if __name__ == '__main__':
    main()
