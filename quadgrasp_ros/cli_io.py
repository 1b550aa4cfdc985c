"""
Input and output of the ``quadgrasp`` command: meshes, grippers, progress, files, tables.

Every input is read and every result computed before any file is written; ``Outputs`` writes
all files at once (temporary files renamed into place), so a failure leaves none behind.

Budgets (``--timeout``): ``Watchdog.deadline`` turns a budget into the core's ``Deadline``
counted from a given start (the command's, a batch job's), made ambient
(``errors.deadline_scope``) around the decomposition and the planning, which check it between
their steps; ``time_left`` is what remains of it for ``plan_grasps``. ``Watchdog.run`` runs
the work in a worker thread and gives up on it shortly after the deadline, so that a step
that cannot check it (an import, loading the compiled kernels on first use) does not hold the
command past its budget.
"""

import dataclasses
import math
import os
import pathlib
import sys
import threading
import time

import numpy as np
from quadgrasp_core.errors import Deadline, PlanningTimeout, QuadgraspError
from quadgrasp_core.presentation.files import open_temporary
from quadgrasp_ros.cli_parser import CliError

# Bounding-box diagonals outside this range (metres) get a hint about --scale.
_PLAUSIBLE_DIAGONAL = (0.005, 3.0)


@dataclasses.dataclass
class LoadedMesh:
    """A mesh ready for the core: arrays in metres and where they came from."""

    name: str
    source: str
    vertices: np.ndarray
    faces: np.ndarray
    scale: float


def load_mesh(spec, scale=1.0):
    """
    Return a ``LoadedMesh`` of a file path or a built-in object name, scaled to metres.

    Parameters
    ----------
    spec : str
        A mesh file trimesh can read, or one of ``presentation.shapes.BUILTIN_OBJECTS``.
    scale : float
        Factor applied to the coordinates (0.001 for a file in millimetres).

    Raises
    ------
    CliError
        When the file is missing or unreadable, or holds no triangles.

    """
    if not (math.isfinite(scale) and scale > 0.0):
        raise CliError(f'--scale must be a finite number > 0, got {scale!r}')
    path = pathlib.Path(spec)
    if path.is_file():
        import trimesh
        try:
            loaded = trimesh.load(str(path), force='mesh', process=False)
        except Exception as error:  # trimesh raises many types for bad files
            detail = str(error).strip().splitlines()
            raise CliError(f'cannot read mesh {spec}: '
                           f'{detail[0] if detail else type(error).__name__}') from error
        vertices = np.asarray(getattr(loaded, 'vertices', np.zeros((0, 3))), dtype=np.float64)
        faces = np.asarray(getattr(loaded, 'faces', np.zeros((0, 3))), dtype=np.int64)
        if faces.ndim != 2 or len(faces) == 0:
            raise CliError(f'cannot read mesh {spec}: no triangles found (is it a mesh file?)')
        name, source = path.stem, str(path)
    else:
        from quadgrasp_core.presentation import shapes  # builds the built-in objects
        if spec in shapes.BUILTIN_OBJECTS:
            vertices, faces = shapes.builtin_object(spec)
            name, source = spec, f'builtin:{spec}'
        elif path.exists():
            raise CliError(f'mesh {spec} is not a regular file')
        else:
            raise CliError(f'mesh {spec}: no such file, and not a built-in object '
                           f'(built-in: {", ".join(shapes.BUILTIN_OBJECTS)})')
    return LoadedMesh(name, source, vertices * float(scale), faces, float(scale))


def scale_hint(mesh):
    """Return a warning when the mesh's size looks like the wrong unit, else ''."""
    finite = mesh.vertices[np.isfinite(mesh.vertices).all(axis=1)]
    if len(finite) == 0:
        return ''
    diagonal = float(np.linalg.norm(finite.max(axis=0) - finite.min(axis=0)))
    low, high = _PLAUSIBLE_DIAGONAL
    if diagonal > high:
        return (f'warning: {mesh.name} is {diagonal:g} m across; if its unit is millimetres, '
                f'pass --scale 0.001')
    if 0.0 < diagonal < low:
        return (f'warning: {mesh.name} is only {diagonal:g} m across; if its unit is not '
                f'metres, pass --scale')
    return ''


def warn_scale(mesh):
    """Print the ``scale_hint`` of ``mesh`` to stderr, when it has one."""
    hint = scale_hint(mesh)
    if hint:
        print(hint, file=sys.stderr)


def print_written(paths):
    """Print ``wrote <path>`` for each of ``paths`` that is set (None and '' are skipped)."""
    for path in paths:
        if path:
            print(f'wrote {path}')


def load_gripper_option(spec):
    """Return the Gripper of a preset name or YAML path, as a CliError when invalid."""
    from quadgrasp_core.gripper import load_gripper
    try:
        return load_gripper(spec)
    except (QuadgraspError, OSError) as error:
        raise CliError(f'--gripper {spec}: {error}') from error


def prepare_object(mesh):
    """
    Return the prepared object of a loaded mesh, translating MeshError into CliError.

    The decomposition checks the thread's ambient deadline (``command_deadline`` in a
    ``deadline_scope``): ``PlanningTimeout`` is raised as it is, for the caller to report.
    """
    from quadgrasp_core.objects import GraspableObject
    try:
        return GraspableObject.from_mesh(mesh.vertices, mesh.faces, name=mesh.name)
    except PlanningTimeout:
        raise
    except QuadgraspError as error:
        raise CliError(f'mesh {mesh.source}: {error}') from error


# A budget may be overrun by this fraction plus OVERRUN_SLACK seconds; the watchdog gives up
# a quarter of that past the deadline (the work's own checks normally stop it before), which
# leaves the rest for the answer.
OVERRUN_FRACTION = 0.10
OVERRUN_SLACK = 0.05
# Seconds between two looks of the watchdog at the work.
WATCH_SLICE = 0.01


class Watchdog:
    """
    Run the work of a command in a worker thread under its current ``--timeout`` deadline.

    The work sets each deadline (``deadline``) as it goes (one per mesh, per gripper) and
    checks it itself; ``run`` waits for the work and, when the current deadline has passed by
    ``grace`` without the work stopping, cancels it (its next check raises) and raises
    ``PlanningTimeout`` at once. Without deadlines ``run`` simply waits.
    """

    def __init__(self):
        self.current = None
        self.label = ''
        self.cancelled = threading.Event()

    def deadline(self, timeout, start, label=''):
        """
        Return the ``Deadline`` of ``timeout`` seconds from ``start`` (None: no budget).

        ``start`` is ``time.perf_counter()`` seconds: when the command (or the batch job, or
        the previous mesh) started, so that reading the file and the decomposition spend the
        same budget as the planning. It becomes the deadline ``run`` watches; ``label`` names
        the work in the watchdog's message.
        """
        self.current = None if timeout is None else Deadline(
            start + float(timeout), self.cancelled, float(timeout))
        self.label = label
        return self.current

    def clear(self):
        """Watch no deadline (the work after the budget: outputs, pictures)."""
        self.current = None

    @staticmethod
    def grace(budget):
        """Return the seconds past a deadline of ``budget`` seconds the watchdog waits."""
        return 0.25 * (OVERRUN_FRACTION * budget + OVERRUN_SLACK)

    def run(self, work):
        """Return ``work()`` run in a worker thread; raise what it raises, or the timeout."""
        outcome = {}

        def target():
            try:
                outcome['value'] = work()
            except BaseException as error:  # handed to the waiting thread
                outcome['error'] = error

        worker = threading.Thread(target=target, name='quadgrasp-command', daemon=True)
        worker.start()
        try:
            while worker.is_alive():
                worker.join(WATCH_SLICE)
                deadline = self.current
                if (worker.is_alive() and deadline is not None
                        and time.perf_counter() > deadline.end + self.grace(deadline.budget)):
                    raise PlanningTimeout('the budget ran out during a step that did not stop '
                                          'in time (an import, loading compiled kernels, ...)')
        finally:
            if worker.is_alive():
                self.cancelled.set()  # the abandoned work stops at its next check
        if 'error' in outcome:
            raise outcome['error']
        return outcome.get('value')


def time_left(deadline, stage):
    """
    Return the seconds left before ``deadline`` (None: no deadline), for ``plan_grasps``.

    Raises ``PlanningTimeout`` (naming ``stage``) when none are left.
    """
    if deadline is None:
        return None
    deadline.check(stage)
    return max(deadline.end - time.perf_counter(), 1e-9)


def timeout_message(source, deadline, error):
    """Return the one-line CliError text of a ``--timeout`` (``deadline``) that ran out."""
    elapsed = time.perf_counter() - (deadline.end - deadline.budget)
    return (f'{source}: timed out after {elapsed:.2f} s ({error}); the --timeout of '
            f'{deadline.budget:g} s covers reading, decomposition and planning: raise --timeout')


class Progress:
    """A progress bar on stderr: tqdm when installed, else a one-line text bar."""

    def __init__(self, total, enabled):
        """Start a bar of ``total`` steps; draw nothing unless ``enabled``."""
        self.total, self.done, self.enabled = total, 0, enabled
        self.text, self.start = '', time.monotonic()
        self._tqdm = None
        if enabled:
            try:
                import tqdm
                self._tqdm = tqdm.tqdm(total=total, file=sys.stderr, unit='step',
                                       dynamic_ncols=True, leave=False)
            except ImportError:
                self._tqdm = None

    def stage(self, text):
        """Show what is being done now."""
        self.text = text
        if not self.enabled:
            return
        if self._tqdm is not None:
            self._tqdm.set_description(text)
        else:
            self._draw()

    def advance(self):
        """Mark one step done."""
        self.done += 1
        if not self.enabled:
            return
        if self._tqdm is not None:
            self._tqdm.update(1)
        else:
            self._draw()

    def _draw(self):
        width = 24
        filled = int(round(width * self.done / max(1, self.total)))
        elapsed = time.monotonic() - self.start
        line = (f'[{"#" * filled}{"." * (width - filled)}] {self.done}/{self.total} '
                f'{elapsed:5.1f}s {self.text}')
        sys.stderr.write('\r' + line[:110].ljust(110))
        sys.stderr.flush()

    def close(self):
        """Remove the bar."""
        if not self.enabled:
            return
        if self._tqdm is not None:
            self._tqdm.close()
        else:
            sys.stderr.write('\r' + ' ' * 110 + '\r')
            sys.stderr.flush()


def progress_enabled(args):
    """Return whether to draw a progress bar (a terminal on stderr, or --progress)."""
    if args.progress is not None:
        return args.progress
    return sys.stderr.isatty()


def plural(number, noun):
    """Return '1 region', '3 regions' and the like."""
    return f'{number} {noun}' + ('' if number == 1 else 's')


class Outputs:
    """Output files written all at once at the end: temporary files renamed into place."""

    def __init__(self):
        self.pending = []

    def add_text(self, path, text):
        """Queue a text file (``-``: standard output, written at commit)."""
        self.pending.append(('text', path, text))

    def add_figure(self, path, figure):
        """Queue a PNG of a matplotlib figure."""
        self.pending.append(('figure', path, figure))

    def commit(self):
        """Write every queued file; on any failure remove them all and raise CliError."""
        temporaries = []
        try:
            for kind, path, payload in self.pending:
                if kind == 'text' and path == '-':
                    continue
                target = pathlib.Path(path)
                if target.is_dir():
                    raise CliError(f'cannot write {path}: it is a directory')
                target.parent.mkdir(parents=True, exist_ok=True)
                handle, temporary = open_temporary(target)
                temporaries.append((temporary, target))
                with os.fdopen(handle, 'wb') as stream:
                    if kind == 'text':
                        stream.write(payload.encode('utf-8'))
                    else:
                        payload.savefig(stream, format='png', facecolor='white')
            for temporary, target in temporaries:
                os.replace(temporary, target)
        except OSError as error:
            for temporary, _ in temporaries:
                if os.path.exists(temporary):
                    os.unlink(temporary)
            raise CliError(f'cannot write output: {error}') from error
        except BaseException:
            for temporary, _ in temporaries:
                if os.path.exists(temporary):
                    os.unlink(temporary)
            raise
        for kind, path, payload in self.pending:
            if kind == 'text' and path == '-':
                sys.stdout.write(payload)
                sys.stdout.flush()


def png_paths(png, meshes):
    """Return one PNG path per mesh: ``png`` itself for one mesh, ``<stem>_<name>`` else."""
    if png is None:
        return [None] * len(meshes)
    if len(meshes) == 1:
        return [png]
    base = pathlib.Path(png)
    names, paths = set(), []
    for index, mesh in enumerate(meshes):
        name = mesh.name if mesh.name not in names else f'{mesh.name}_{index}'
        names.add(name)
        paths.append(str(base.with_name(f'{base.stem}_{name}{base.suffix or ".png"}')))
    return paths


def check_writable(*paths):
    """Raise CliError early when an output's directory cannot be created or written."""
    for path in paths:
        if path is None or path == '-':
            continue
        target = pathlib.Path(path)
        if target.is_dir():
            raise CliError(f'cannot write {path}: it is a directory')
        parent = target.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not os.access(parent, os.W_OK):
            raise CliError(f'cannot write {path}: directory {parent} is not writable')


def region_table(decomposition):
    """Return the text table of regions printed by ``segment``."""
    from quadgrasp_core.serving.records import surface_name
    lines = [f'{"id":>4s}  {"type":<22s}{"faces":>6s}{"area cm2":>10s}{"fit err":>10s}'
             f'  {"semi-axes / length (mm)":<30s}']
    for region in decomposition.regions:
        semi = np.asarray(region.semi_axes, dtype=np.float64) * 1000.0
        if int(region.surface_type) == 3:  # elliptic cylinder: end ellipse and length
            shape = f'{semi[0]:.1f} x {semi[1]:.1f}, l {region.length * 1000.0:.1f}'
        elif int(region.surface_type) in (1, 2):
            shape = ' x '.join(f'{s:.1f}' for s in semi)
        else:
            shape = ''
        lines.append(f'{region.id:>4d}  {surface_name(region.surface_type):<22s}'
                     f'{len(region.face_indices):>6d}{region.area * 1e4:>10.2f}'
                     f'{region.fit_error:>10.2e}  {shape:<30s}')
    return '\n'.join(lines) + '\n'


def planned_grasp_table(grasps):
    """Return the ``grasp_table`` of planned grasps (``grasping.results.Grasp``), forces too."""
    from quadgrasp_core.serving.records import surface_name
    return grasp_table([(g.rank, g.quality, g.opening_width, surface_name(g.surface_type),
                         g.surface_id, g.position, g.quaternion_xyzw) for g in grasps],
                       forces=[g.recommended_grip_force for g in grasps])


def grasp_table(rows, forces=None):
    """
    Return a ranked grasp table from rows of (rank, quality, opening, type, id, p, q).

    ``forces``: the recommended grip force of each row, newtons (a last column), or None.
    """
    rows = list(rows)
    labels = [f'{surface} #{surface_id}' for _, _, _, surface, surface_id, _, _ in rows]
    width = max([20] + [len(label) for label in labels]) + 2  # two spaces after the longest
    lines = [f'{"rank":>4s}  {"quality":>8s}  {"opening":>8s}  {"surface":<{width}s}'
             f'{"position (m)":<28s}  {"quaternion (x, y, z, w)":<34s}'
             + ('  grip (N)' if forces is not None else '')]
    for i, (rank, quality, opening, _, _, position, quaternion) in enumerate(rows):
        p = ', '.join(f'{v:+.4f}' for v in position)
        q = ', '.join(f'{v:+.3f}' for v in quaternion)
        lines.append(f'{rank:>4d}  {quality:>8.4f}  {opening * 1000:>5.1f} mm  '
                     f'{labels[i]:<{width}s}{p:<28s}  {q:<34s}'
                     + (f'  {forces[i]:>8.2f}' if forces is not None else ''))
    return '\n'.join(lines) + '\n'
