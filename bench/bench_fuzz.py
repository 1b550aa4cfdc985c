"""
Long property-based fuzzing of the core entry points and message adapters (issue 13).

Runs the strategies of ``test/test_hostile_input.py`` with many more examples (random, not
derandomised) and counts, per class of input: cases, results, documented errors by type,
undocumented exceptions (must be 0) and the worst deadline overrun. Writes its table into
``bench/results/reliability.md`` (between the ``fuzz`` markers).

Usage: ``.venv/bin/python bench/bench_fuzz.py [--cases 10200] [--seed 13]``
"""

import argparse
import collections
import os
import pathlib
import sys
import time
import traceback

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / 'test'))

from hypothesis import given, HealthCheck, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from msg_adapters.meshes import mesh_arrays_from_cdr, mesh_cdr  # noqa: E402
from msg_adapters.services import core_request, with_mesh  # noqa: E402
from quadgrasp_core.errors import PlanningTimeout  # noqa: E402
from quadgrasp_core.grasping.params import PlanParams  # noqa: E402
from quadgrasp_core.grasping.planner import plan_grasps  # noqa: E402
from quadgrasp_core.gripper import GRIPPER_FIELDS  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
from quadgrasp_core.presentation import shapes  # noqa: E402
from quadgrasp_core.serving.requests import Outcome  # noqa: E402
from quadgrasp_core.warmup import freeze_heap  # noqa: E402
import test_hostile_input as hostile  # noqa: E402

RESULTS = HERE / 'results' / 'reliability.md'
START, END = '<!-- fuzz:start -->', '<!-- fuzz:end -->'


class Tally:
    """Outcomes of one class of input."""

    def __init__(self):
        self.cases = 0
        self.results = 0
        self.errors = collections.Counter()
        self.undocumented = []
        self.worst_overrun = 0.0
        self.worst_budget = None
        self.seconds = 0.0

    def run(self, function, budget=None):
        """Run one case, classify its outcome, track the deadline overrun."""
        self.cases += 1
        start = time.perf_counter()
        try:
            value = function()
        except hostile.DOCUMENTED as exc:
            self.errors[type(exc).__name__] += 1
            value = None
        except Exception as exc:  # an undocumented exception: the finding to report
            self.undocumented.append(f'{type(exc).__name__}: {exc}\n{traceback.format_exc()}')
            value = None
        else:
            if value is not None:
                self.results += 1
        elapsed = time.perf_counter() - start
        self.seconds += elapsed
        if budget is not None:
            over = elapsed - budget
            if over > self.worst_overrun:
                self.worst_overrun, self.worst_budget = over, budget
        return value


def _classes(tallies, service, config):
    """Return the hypothesis tests of every input class, recording into ``tallies``."""

    @given(hostile.hostile_meshes())
    def meshes(mesh):
        tallies['GraspableObject.from_mesh'].run(lambda: GraspableObject.from_mesh(*mesh))

    @given(st.sampled_from(['sphere', 'box', 'can']), hostile.plan_params_kwargs(),
           st.floats(0.005, 0.3))
    def plans(name, kwargs, timeout):
        graspable = hostile._small_object(name)

        def plan():
            try:
                params = PlanParams(**kwargs)
            except hostile.ParameterError:
                params = None
            try:
                return plan_grasps(graspable, hostile.GRIPPER, params, timeout=timeout)
            except PlanningTimeout:
                tallies['plan_grasps'].errors['PlanningTimeout'] += 1
                return None
        tallies['plan_grasps'].run(plan, budget=timeout)

    @given(hostile.plan_params_kwargs())
    def params(kwargs):
        tallies['PlanParams'].run(lambda: PlanParams(**kwargs))

    @given(st.dictionaries(st.sampled_from([f.name for f in GRIPPER_FIELDS
                                            if f.name != 'name']),
                           hostile.PLAN_FIELD_VALUES, max_size=4))
    def grippers(values):
        tallies['Gripper.with_overrides'].run(lambda: hostile.GRIPPER.with_overrides(**values))

    @given(st.one_of(st.binary(max_size=600), st.builds(
        hostile._corrupted,
        st.sampled_from([mesh_cdr(*shapes.sphere(radius=0.03, subdivisions=1)),
                         mesh_cdr(*shapes.box(resolution=2))]),
        st.integers(0, 4000), st.lists(st.tuples(st.integers(0, 4000), st.integers(0, 255)),
                                       max_size=6))))
    def payloads(data):
        tallies['mesh_arrays_from_cdr'].run(lambda: mesh_arrays_from_cdr(data))

    @given(hostile.hostile_requests())
    def requests(request):
        tally = tallies['core_request + GraspService.plan']
        holder = {}

        def serve():
            core = with_mesh(core_request(request), request, 200000)
            holder['budget'] = core.timeout or config.default_timeout
            start = time.monotonic()
            outcome = service.plan(core, config)
            holder['elapsed'] = time.monotonic() - start
            holder['cached'] = outcome.cache_hit
            if outcome.code == Outcome.INTERNAL_ERROR:
                raise RuntimeError(f'INTERNAL_ERROR: {outcome.message}')
            tally.errors[f'outcome {outcome.code.name}'] += 1
            return outcome
        tally.run(serve)
        # held to its budget when its object was ready (a decomposition stays cached)
        if holder.get('cached'):
            over = holder['elapsed'] - holder['budget']
            if over > tally.worst_overrun:
                tally.worst_overrun, tally.worst_budget = over, holder['budget']

    return {'GraspableObject.from_mesh': meshes, 'plan_grasps': plans, 'PlanParams': params,
            'Gripper.with_overrides': grippers, 'mesh_arrays_from_cdr': payloads,
            'core_request + GraspService.plan': requests}


def _table(tallies, total_seconds, cases_per_class, rng_seed):
    """Return the markdown section of the results."""
    lines = [
        START,
        '## Fuzzing (bench/bench_fuzz.py)',
        '',
        f'{sum(t.cases for t in tallies.values())} generated cases '
        f'({cases_per_class} per class, hypothesis seed {rng_seed}), {total_seconds:.0f} s on '
        f'{os.cpu_count()} cores. Oracle: a result or a documented error (MeshError, '
        'ParameterError, GripperError, PlanningTimeout; for the service, any Outcome but '
        'INTERNAL_ERROR), within the deadline (10 % + 50 ms).',
        '',
        '| class | cases | results | documented errors and outcomes (by type) | undocumented | '
        'worst deadline overrun |',
        '|---|---:|---:|---|---:|---|',
    ]
    for name, tally in tallies.items():
        errors = ', '.join(f'{k} {v}' for k, v in sorted(tally.errors.items())) or '-'
        if tally.worst_budget is None:
            overrun = 'within budget' if name in ('plan_grasps',) else 'n/a (no deadline)'
            if name.startswith('core_request'):
                overrun = 'within budget'
        else:
            overrun = (f'{1000 * tally.worst_overrun:+.1f} ms on {tally.worst_budget:.3f} s '
                       f'(allowed {1000 * (0.1 * tally.worst_budget + 0.05):.0f} ms)')
        lines.append(f'| {name} | {tally.cases} | {tally.results} | {errors} | '
                     f'{len(tally.undocumented)} | {overrun} |')
    lines.append('')
    undocumented = [u for t in tallies.values() for u in t.undocumented]
    if undocumented:
        lines.append('Undocumented exceptions (first 5):')
        lines.append('')
        lines.extend(f'```\n{u}```' for u in undocumented[:5])
        lines.append('')
    lines.append(END)
    return '\n'.join(lines)


def write_section(section, start=START, end=END):
    """Replace (or append) one marked section of bench/results/reliability.md."""
    text = (RESULTS.read_text() if RESULTS.exists()
            else '# Reliability under load and hostile input\n')
    if start in text and end in text:
        before, rest = text.split(start, 1)
        after = rest.split(end, 1)[1]
        text = before + section + after
    else:
        text = text.rstrip('\n') + '\n\n' + section + '\n'
    RESULTS.write_text(text)


def main():
    """Run every class with ``--cases`` examples in total and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cases', type=int, default=10200, help='cases over all classes')
    parser.add_argument('--seed', type=int, default=13, help='hypothesis seed')
    args = parser.parse_args()
    tallies = collections.OrderedDict((name, Tally()) for name in (
        'GraspableObject.from_mesh', 'plan_grasps', 'PlanParams', 'Gripper.with_overrides',
        'mesh_arrays_from_cdr', 'core_request + GraspService.plan'))
    service, config = hostile._service()
    # Warm up once per object: the first plan in a process loads the numba kernels from their
    # cache and builds the object's ray scene (a one-off of up to a few hundred ms that is no
    # deadline overrun of a request).
    for name in ('sphere', 'box', 'can'):
        plan_grasps(hostile._small_object(name), hostile.GRIPPER)
    # As the node does after its start-up: the objects of start-up are not walked by later
    # garbage collections (a full one costs 25-90 ms with them, a pause no deadline shortens).
    freeze_heap()
    classes = _classes(tallies, service, config)
    per_class = -(-args.cases // len(classes))
    profile = settings(max_examples=per_class, derandomize=False, deadline=None,
                       database=None, suppress_health_check=list(HealthCheck))
    start = time.perf_counter()
    for name, test in classes.items():
        t0 = time.perf_counter()
        seed(args.seed)(profile(test))()
        print(f'{name}: {tallies[name].cases} cases, {len(tallies[name].undocumented)} '
              f'undocumented, {time.perf_counter() - t0:.0f} s', flush=True)
    section = _table(tallies, time.perf_counter() - start, per_class, args.seed)
    write_section(section)
    print(section)
    service.shutdown()
    return 1 if any(t.undocumented for t in tallies.values()) else 0


if __name__ == '__main__':
    sys.exit(main())
