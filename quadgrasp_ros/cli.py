"""
The ``quadgrasp`` command: decompose meshes, plan grasps offline, and run the ROS demo.

Subcommands::

    quadgrasp segment MESH [--scale S] [--json FILE] [--png FILE]
    quadgrasp plan MESH... [--gripper PRESET|YAML] [--top N] [--scale S] [--min-quality Q]
                           [--timeout T] [--json FILE] [--png FILE]
    quadgrasp demo [--object NAME] [--gripper PRESET|YAML] [--top N] [--png FILE]
    quadgrasp objects

MESH is a file trimesh reads (STL, OBJ, PLY, GLB, OFF, ...) or the name of a built-in object
(``quadgrasp objects`` lists them). ``segment`` and ``plan`` never import ROS; ``demo`` starts
the real node in-process with rclpy. The JSON formats are documented in the README
(section "The quadgrasp command").

Exit status: 0 success; 1 an error (one line on stderr, no output file written); 2 bad
command-line usage; 3 ``plan``/``demo`` ran but found no grasp for at least one mesh (the
outputs are written and say why).
"""

import argparse
import dataclasses
import json
import math
import os
import pathlib
import sys
import time

import numpy as np

# When this module was imported: the demo's wall time counts from here (imports included).
_IMPORTED = time.monotonic()

#: Exit status of a run that found grasps for every mesh.
EXIT_OK = 0
#: Exit status of an error (bad file, bad gripper, bad value); nothing is written.
EXIT_ERROR = 1
#: Exit status of bad command-line usage (argparse's convention).
EXIT_USAGE = 2
#: Exit status when planning ran but some mesh got no grasp.
EXIT_NO_GRASP = 3

#: Default picture of ``quadgrasp demo`` (relative to the working directory).
DEFAULT_DEMO_PNG = os.path.join('out', 'demo.png')
#: Default built-in object of ``quadgrasp demo``.
DEFAULT_DEMO_OBJECT = 'duck'
#: Version of the JSON documents written by ``segment`` and ``plan``.
JSON_VERSION = 1
# RESULT_* codes of PlanGrasps.srv that mean "planned, but no grasp" (exit status 3).
PLAN_NO_SURFACE, PLAN_NO_GRASP = 5, 6

# Bounding-box diagonals outside this range (metres) get a hint about --scale.
_PLAUSIBLE_DIAGONAL = (0.005, 3.0)


class CliError(Exception):
    """An error reported as one line on stderr with exit status 1."""


@dataclasses.dataclass
class LoadedMesh:
    """A mesh ready for the core: arrays in metres and where they came from."""

    name: str
    source: str
    vertices: np.ndarray
    faces: np.ndarray
    scale: float


def _surface_name(surface_type):
    """Return the lower-case name of a SURFACE_* number ('elliptic_cylinder', ...)."""
    from quadgrasp_core.surfaces import SurfaceType
    try:
        return SurfaceType(int(surface_type)).name.lower()
    except ValueError:
        return f'type_{int(surface_type)}'


def load_mesh(spec, scale=1.0):
    """
    Return a ``LoadedMesh`` of a file path or a built-in object name, scaled to metres.

    Parameters
    ----------
    spec : str
        A mesh file trimesh can read, or one of ``quadgrasp_core.shapes.BUILTIN_OBJECTS``.
    scale : float
        Factor applied to the coordinates (0.001 for a file in millimetres).

    Raises
    ------
    CliError
        When the file is missing or unreadable, or holds no triangles.

    """
    from quadgrasp_core import shapes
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
    elif spec in shapes.BUILTIN_OBJECTS:
        vertices, faces = shapes.builtin_object(spec)
        name, source = spec, f'builtin:{spec}'
    elif path.exists():
        raise CliError(f'mesh {spec} is not a regular file')
    else:
        raise CliError(f'mesh {spec}: no such file, and not a built-in object '
                       f'(built-in: {", ".join(shapes.BUILTIN_OBJECTS)})')
    return LoadedMesh(name, source, vertices * float(scale), faces, float(scale))


def _scale_hint(mesh):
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


def _count(number, noun):
    """Return '1 region', '3 regions' and the like."""
    return f'{number} {noun}' + ('' if number == 1 else 's')


def _finite(value):
    """Return a float for JSON: None for inf or NaN."""
    value = float(value)
    return value if math.isfinite(value) else None


def _vector(values):
    """Return a list of floats for JSON (None for non-finite entries)."""
    return [_finite(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def _mesh_json(mesh, decomposition=None):
    """Return the JSON description of a loaded (and possibly cleaned) mesh."""
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    info = {
        'name': mesh.name,
        'source': mesh.source,
        'scale': mesh.scale,
        'input_vertices': int(len(mesh.vertices)),
        'input_faces': int(len(mesh.faces)),
        'bounds': [_vector(low), _vector(high)],
    }
    if decomposition is not None:
        clean = decomposition.mesh
        info['vertices'] = int(len(clean.vertices))
        info['faces'] = int(len(clean.faces))
        report = clean.report
        if dataclasses.is_dataclass(report):
            info['intake'] = {key: (value if isinstance(value, (bool, str)) else
                                    int(value) if isinstance(value, (int, np.integer)) else
                                    _finite(value) if isinstance(value, (float, np.floating))
                                    else str(value))
                              for key, value in dataclasses.asdict(report).items()}
    return info


def region_json(region):
    """Return the JSON object of one decomposition region (see the README)."""
    return {
        'id': int(region.id),
        'type': _surface_name(region.surface_type),
        'type_id': int(region.surface_type),
        'faces': int(len(region.face_indices)),
        'area': _finite(region.area),
        'fit_error': _finite(region.fit_error),
        'centroid': _vector(region.centroid),
        'center': _vector(region.center),
        'axes': [_vector(np.asarray(region.rotation)[:, k]) for k in range(3)],
        'semi_axes': _vector(region.semi_axes),
        'length': _finite(region.length),
        'uvw': _vector(region.uvw),
        'convex': bool(region.convex),
        'curvature_range': _vector(region.curvature_range),
        'coefficients': _vector(region.coefficients),
    }


def grasp_json(grasp):
    """Return the JSON object of one grasp (see the README)."""
    rotation = np.asarray(grasp.rotation, dtype=np.float64)
    contacts = []
    for pad, contact in zip(('-y', '+y'), grasp.contacts):
        contacts.append({
            'pad': pad,
            'area': _finite(contact.area),
            'e_n': _finite(contact.e_n),
            'e_n_ciocarlie': _finite(contact.e_n_ciocarlie),
            'normal_force': _finite(contact.normal_force),
            'max_pressure': _finite(contact.max_pressure),
            'centroid': _vector(contact.centroid),
            'normal': _vector(contact.normal),
            'method': str(contact.method),
        })
    return {
        'rank': int(grasp.rank),
        'position': _vector(grasp.position),
        'quaternion_xyzw': _vector(grasp.quaternion_xyzw),
        'approach': _vector(rotation[:, 2]),
        'closing': _vector(rotation[:, 1]),
        'quality': _finite(grasp.quality),
        'quality_l1': _finite(grasp.quality_l1),
        'quality_linf': _finite(grasp.quality_linf),
        'opening_width': _finite(grasp.opening_width),
        'surface_id': int(grasp.surface_id),
        'surface_type': _surface_name(grasp.surface_type),
        'surface_type_id': int(grasp.surface_type),
        'contacts': contacts,
    }


def _plain(mapping):
    """Return a dict of str -> int/float (JSON-safe) from a counts or timings mapping."""
    out = {}
    for key, value in dict(mapping).items():
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            out[str(key)] = int(value)
        else:
            out[str(key)] = _finite(value)
    return out


def _input_face_labels(decomposition, input_faces):
    """Return the region id of every input face (-1 where intake dropped the face)."""
    labels = np.full(input_faces, -1, dtype=np.int64)
    source = np.asarray(decomposition.mesh.source_faces, dtype=np.int64)
    labels[source] = np.asarray(decomposition.face_labels, dtype=np.int64)
    return labels


def _render_decomposition(mesh, decomposition, grasps=None, gripper=None, title='', subtitle='',
                          max_grasps=None, note=''):
    """Return a figure of the cleaned mesh coloured by region type, with grasps."""
    from quadgrasp_core import rendering
    clean = decomposition.mesh
    region_types = np.array([int(r.surface_type) for r in decomposition.regions],
                            dtype=np.int64)
    options = {}
    if max_grasps is not None:
        options['max_grasps'] = max_grasps
    return rendering.render_figure(
        clean.vertices, clean.faces, face_labels=decomposition.face_labels,
        region_types=region_types, grasps=grasps, gripper=gripper, title=title,
        subtitle=subtitle, note=note, **options)


class _Outputs:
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
        from quadgrasp_core.rendering import open_temporary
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


def _png_paths(png, meshes):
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


def _check_writable(*paths):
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


def _decompose(mesh):
    """Return the decomposition of a loaded mesh, translating MeshError into CliError."""
    from quadgrasp_core.decomposition import decompose
    from quadgrasp_core.errors import QuadgraspError
    try:
        return decompose(mesh.vertices, mesh.faces)
    except QuadgraspError as error:
        raise CliError(f'mesh {mesh.source}: {error}') from error


def _format_region_table(decomposition):
    """Return the text table of regions printed by ``segment``."""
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
        lines.append(f'{region.id:>4d}  {_surface_name(region.surface_type):<22s}'
                     f'{len(region.face_indices):>6d}{region.area * 1e4:>10.2f}'
                     f'{region.fit_error:>10.2e}  {shape:<30s}')
    return '\n'.join(lines) + '\n'


def _format_grasp_table(rows):
    """Return a ranked grasp table from rows of (rank, quality, opening, type, id, p, q)."""
    lines = [f'{"rank":>4s}  {"quality":>8s}  {"opening":>8s}  {"surface":<22s}'
             f'{"position (m)":<28s}  {"quaternion (x, y, z, w)":<34s}']
    for rank, quality, opening, surface, surface_id, position, quaternion in rows:
        p = ', '.join(f'{v:+.4f}' for v in position)
        q = ', '.join(f'{v:+.3f}' for v in quaternion)
        lines.append(f'{rank:>4d}  {quality:>8.4f}  {opening * 1000:>5.1f} mm  '
                     f'{f"{surface} #{surface_id}":<22s}{p:<28s}  {q:<34s}')
    return '\n'.join(lines) + '\n'


def cmd_segment(args):
    """Run ``quadgrasp segment``; return the exit status."""
    _check_writable(args.json, args.png)
    mesh = load_mesh(args.mesh, args.scale)
    hint = _scale_hint(mesh)
    if hint:
        print(hint, file=sys.stderr)
    progress = Progress(2 if args.png else 1, _progress_enabled(args))
    try:
        progress.stage(f'{mesh.name}: decomposing')
        decomposition = _decompose(mesh)
        progress.advance()
        outputs = _Outputs()
        if args.png:
            progress.stage(f'{mesh.name}: rendering')
            counts = {}
            for region in decomposition.regions:
                counts[region.surface_type] = counts.get(region.surface_type, 0) + 1
            subtitle = (f'{len(decomposition.mesh.faces)} faces, {len(decomposition.regions)} '
                        f'regions; decomposition {decomposition.timings.get("total", 0.0):.2f} s'
                        if 'total' in decomposition.timings else
                        f'{len(decomposition.mesh.faces)} faces, '
                        f'{_count(len(decomposition.regions), "region")}')
            outputs.add_figure(args.png, _render_decomposition(
                mesh, decomposition, title=f'{mesh.name}: surface decomposition',
                subtitle=subtitle))
            progress.advance()
    finally:
        progress.close()
    if args.json:
        document = {
            'format': 'quadgrasp-segment',
            'version': JSON_VERSION,
            'mesh': _mesh_json(mesh, decomposition),
            'regions': [region_json(r) for r in decomposition.regions],
            'face_labels': _input_face_labels(decomposition, len(mesh.faces)).tolist(),
            'timings': _plain(decomposition.timings),
        }
        outputs.add_text(args.json, json.dumps(document, indent=1, allow_nan=False) + '\n')
    outputs.commit()
    if args.json != '-':
        print(f'{mesh.name} ({mesh.source}): {len(decomposition.mesh.faces)} faces, '
              f'{_count(len(decomposition.regions), "region")}')
        sys.stdout.write(_format_region_table(decomposition))
        for path in (args.json, args.png):
            if path:
                print(f'wrote {path}')
    return EXIT_OK


def _plan_params(args):
    """Return the core PlanParams of the command line's options."""
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.planner import PlanParams
    values = {'max_grasps': args.top}
    if args.min_quality is not None:
        values['min_quality'] = args.min_quality
    try:
        return PlanParams(**values)
    except (QuadgraspError, TypeError, ValueError) as error:
        raise CliError(f'bad planning option: {error}') from error


def _load_gripper(spec):
    """Return the Gripper of a preset name or YAML path, as a CliError when invalid."""
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.gripper import load_gripper
    try:
        return load_gripper(spec)
    except (QuadgraspError, OSError) as error:
        raise CliError(f'--gripper {spec}: {error}') from error


def _no_grasp_message(counts):
    """Return why a plan found no grasp, from the planner's counts."""
    if not counts.get('surfaces_graspable', 0):
        return (f'no graspable surface: {counts.get("surfaces_found", 0)} regions found, none '
                f'an ellipsoid or elliptic cylinder within the curvature threshold')
    rejected = {key[len('rejected_'):]: value for key, value in counts.items()
                if key.startswith('rejected_') and value}
    detail = ', '.join(f'{key} {value}' for key, value in sorted(rejected.items()))
    return (f'no feasible grasp among {counts.get("candidates_generated", 0)} candidates '
            f'(rejected: {detail or "none"})')


def cmd_plan(args):
    """Run ``quadgrasp plan``; return the exit status."""
    if args.top < 1:
        raise CliError(f'--top must be >= 1, got {args.top}')
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CliError(f'--timeout must be a finite number of seconds > 0, got {args.timeout}')
    if args.min_quality is not None and not (math.isfinite(args.min_quality)
                                             and args.min_quality >= 0):
        raise CliError(f'--min-quality must be finite and >= 0, got {args.min_quality}')
    gripper = _load_gripper(args.gripper)
    # Every input is read before any work, so a bad file fails fast.
    meshes = [load_mesh(spec, args.scale) for spec in args.mesh]
    png_paths = _png_paths(args.png, meshes)
    _check_writable(args.json, *png_paths)
    from quadgrasp_core.errors import PlanningTimeout
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.planner import plan_grasps
    params = _plan_params(args)
    for mesh in meshes:
        hint = _scale_hint(mesh)
        if hint:
            print(hint, file=sys.stderr)
    steps_per_mesh = 3 if args.png else 2
    progress = Progress(steps_per_mesh * len(meshes), _progress_enabled(args))
    outputs = _Outputs()
    results = []
    try:
        for index, mesh in enumerate(meshes):
            tag = f'[{index + 1}/{len(meshes)}] {mesh.name}' if len(meshes) > 1 else mesh.name
            progress.stage(f'{tag}: decomposing')
            started = time.perf_counter()
            decomposition = _decompose(mesh)
            decomposition_seconds = time.perf_counter() - started
            progress.advance()
            progress.stage(f'{tag}: planning')
            try:
                result = plan_grasps(mesh.vertices, mesh.faces, gripper, params=params,
                                     decomposition=decomposition, timeout=args.timeout)
            except PlanningTimeout as error:
                raise CliError(f'mesh {mesh.source}: planning timed out ({error}); raise '
                               f'--timeout') from error
            except QuadgraspError as error:
                raise CliError(f'mesh {mesh.source}: {error}') from error
            progress.advance()
            grasps = list(result.grasps)
            message = (_count(len(grasps), 'grasp') if grasps
                       else _no_grasp_message(result.counts))
            # The planner got the decomposition ready-made: account for its time here.
            timings = dict(result.timings)
            timings['decomposition'] = decomposition_seconds
            timings['total'] = decomposition_seconds + float(result.timings.get('total', 0.0))
            results.append((mesh, decomposition, result, message, timings))
            if png_paths[index]:
                progress.stage(f'{tag}: rendering')
                subtitle = (f'{len(decomposition.mesh.faces)} faces, '
                            f'{_count(len(decomposition.regions), "region")}, '
                            f'{_count(len(grasps), "grasp")} '
                            f'for {gripper.name}; decomposed and planned in '
                            f'{timings["total"]:.2f} s')
                outputs.add_figure(png_paths[index], _render_decomposition(
                    mesh, decomposition, grasps, gripper,
                    title=f'{mesh.name}: top grasps', subtitle=subtitle,
                    max_grasps=min(args.top, 5), note='' if grasps else message))
                progress.advance()
    finally:
        progress.close()
    if args.json:
        document = {
            'format': 'quadgrasp-plan',
            'version': JSON_VERSION,
            'gripper': {key: (_finite(value) if isinstance(value, float) else value)
                        for key, value in gripper.to_dict().items()},
            'params': {'top': args.top, 'min_quality': args.min_quality,
                       'timeout': args.timeout, 'scale': args.scale},
            'results': [{
                'mesh': _mesh_json(mesh, decomposition),
                'success': bool(result.grasps),
                'message': message,
                'grasps': [grasp_json(g) for g in result.grasps],
                'counts': _plain(result.counts),
                'timings': _plain(timings),
                'decomposition_timings': _plain(decomposition.timings),
                'torque_scale': _finite(result.torque_scale),
            } for mesh, decomposition, result, message, timings in results],
        }
        outputs.add_text(args.json, json.dumps(document, indent=1, allow_nan=False) + '\n')
    outputs.commit()
    if args.json != '-':
        for mesh, decomposition, result, message, timings in results:
            print(f'{mesh.name} ({mesh.source}): {_count(len(decomposition.regions), "region")}, '
                  f'{message} [{gripper.name}, {timings["total"]:.2f} s]')
            if result.grasps:
                rows = [(g.rank, g.quality, g.opening_width, _surface_name(g.surface_type),
                         g.surface_id, g.position, g.quaternion_xyzw) for g in result.grasps]
                sys.stdout.write(_format_grasp_table(rows))
        for path in [args.json] + [p for p in png_paths if p]:
            if path:
                print(f'wrote {path}')
    if any(not entry[2].grasps for entry in results):
        return EXIT_NO_GRASP
    return EXIT_OK


def cmd_objects(args):
    """Run ``quadgrasp objects``: list the built-in objects and gripper presets."""
    from quadgrasp_core import shapes
    from quadgrasp_core.gripper import available_grippers
    print('built-in objects:')
    for name in shapes.BUILTIN_OBJECTS:
        vertices, faces = shapes.builtin_object(name)
        size = vertices.max(axis=0) - vertices.min(axis=0)
        print(f'  {name:<18s} {len(faces):>6d} faces  '
              f'{size[0] * 1000:.0f} x {size[1] * 1000:.0f} x {size[2] * 1000:.0f} mm')
    print('gripper presets: ' + ', '.join(available_grippers()))
    return EXIT_OK


def _demo_grasps(arrays):
    """Return drawable grasp records from ``msg_adapters.services.response_arrays``."""
    grasps = []
    for index in range(len(arrays['qualities'])):
        grasps.append({
            'rank': index + 1,
            'position': arrays['positions'][index],
            'rotation': arrays['rotations'][index],
            'quaternion': arrays['quaternions'][index],
            'quality': float(arrays['qualities'][index]),
            'opening_width': float(arrays['opening_widths'][index]),
            'surface_id': int(arrays['surface_ids'][index]),
            'surface_type': int(arrays['surface_types'][index]),
        })
    return grasps


def _call_node(vertices, faces, args, progress):
    """
    Start the node in-process, publish the mesh, call the service; return what came back.

    Returns ``(response, gripper, seconds)``: the PlanGrasps response, the node's gripper and
    the wall time from starting ROS to the answer.
    """
    try:
        from msg_adapters.meshes import mesh_msg
        from msg_adapters.services import plan_request
        from quadgrasp_interfaces.srv import PlanGrasps
        from quadgrasp_ros.grasp_planner import GraspPlannerNode
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.qos import DurabilityPolicy
        from rclpy.qos import QoSProfile
        from rclpy.qos import ReliabilityPolicy
        from shape_msgs.msg import Mesh
    except ImportError as error:
        raise CliError(f'the demo needs ROS 2 Jazzy (rclpy) and the built quadgrasp_interfaces '
                       f'package (scripts/setup.sh): {error}') from error
    start = time.monotonic()
    deadline = start + args.timeout
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = client_node = executor = None
    try:
        overrides = [Parameter('gripper', value=args.gripper)] if args.gripper else []
        progress.stage('starting the grasp_planner node')
        try:
            node = GraspPlannerNode(context=context, parameter_overrides=overrides)
        except Exception as error:  # a bad gripper parameter is rejected here
            raise CliError(f'the node did not start: {error}') from error
        client_node = rclpy.create_node('quadgrasp_demo', context=context)
        executor = MultiThreadedExecutor(num_threads=4, context=context)
        executor.add_node(node)
        executor.add_node(client_node)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        publisher = client_node.create_publisher(
            Mesh, node.get_parameter('mesh_topic').value, latched)
        client = client_node.create_client(PlanGrasps, node.get_parameter('service_name').value)
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise CliError('the plan_grasps service did not come up; raise --timeout')
            executor.spin_once(timeout_sec=0.05)
        progress.advance()
        progress.stage(f'publishing {args.object} on {publisher.topic_name}')
        publisher.publish(mesh_msg(vertices, faces))
        progress.advance()
        progress.stage(f'calling {client.srv_name}')
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise CliError(f'no answer from plan_grasps within {args.timeout:g} s; raise '
                               f'--timeout')
            # No inline mesh: the node plans on the last mesh received on its topic.
            request = plan_request(max_grasps=args.top, timeout=remaining)
            future = client.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=remaining)
            if not future.done():
                raise CliError(f'no answer from plan_grasps within {args.timeout:g} s; raise '
                               f'--timeout')
            response = future.result()
            if response.result_code != PlanGrasps.Response.RESULT_NO_MESH:
                break
            # The mesh is still in flight on the topic: let it arrive and ask again.
            executor.spin_once(timeout_sec=0.1)
        progress.advance()
        gripper = node.settings.gripper
        return response, gripper, time.monotonic() - start
    finally:
        if executor is not None:
            executor.shutdown()
        for item in (client_node, node):
            if item is not None:
                item.destroy_node()
        rclpy.try_shutdown(context=context)


def cmd_demo(args):
    """Run ``quadgrasp demo``; return the exit status."""
    from quadgrasp_core import shapes
    if args.object not in shapes.BUILTIN_OBJECTS:
        raise CliError(f'--object {args.object}: not a built-in object '
                       f'(built-in: {", ".join(shapes.BUILTIN_OBJECTS)})')
    if args.top < 1:
        raise CliError(f'--top must be >= 1, got {args.top}')
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CliError(f'--timeout must be a finite number of seconds > 0, got {args.timeout}')
    if args.gripper:
        _load_gripper(args.gripper)  # fail before starting ROS
    _check_writable(args.png)
    vertices, faces = shapes.builtin_object(args.object)
    progress = Progress(5, _progress_enabled(args))
    try:
        response, gripper, service_seconds = _call_node(vertices, faces, args, progress)
        from msg_adapters.services import response_arrays
        from msg_adapters.services import RESULT_NAMES
        arrays = response_arrays(response)
        grasps = _demo_grasps(arrays)
        # The picture's colours: the same decomposition (default parameters, deterministic)
        # computed here, since the service returns poses, not regions.
        progress.stage('rendering')
        mesh = LoadedMesh(args.object, f'builtin:{args.object}', vertices, faces, 1.0)
        decomposition = _decompose(mesh)
        subtitle = (f'ROS 2 demo: grasp_planner node, {len(faces)} faces, '
                    f'{_count(response.surfaces_found, "region")}, '
                    f'{_count(len(grasps), "grasp")} for '
                    f'{gripper.name}; node time {response.time_total:.2f} s')
        figure = _render_decomposition(mesh, decomposition, grasps, gripper,
                                       title=f'{args.object}: top grasps', subtitle=subtitle,
                                       max_grasps=min(args.top, 5),
                                       note='' if grasps else response.message)
        outputs = _Outputs()
        outputs.add_figure(args.png, figure)
        outputs.commit()
        progress.advance()
    finally:
        progress.close()
    code = RESULT_NAMES.get(response.result_code, str(response.result_code))
    print(f'{args.object}: {code}: {response.message}')
    if grasps:
        rows = [(g['rank'], g['quality'], g['opening_width'], _surface_name(g['surface_type']),
                 g['surface_id'], g['position'], g['quaternion']) for g in grasps]
        sys.stdout.write(_format_grasp_table(rows))
        areas, e_n = arrays['contact_areas'], arrays['eccentricities']
        print('contacts (pad -y, pad +y): ' + '; '.join(
            f'#{i + 1} area {areas[i, 0] * 1e6:.0f}/{areas[i, 1] * 1e6:.0f} mm2 e_n '
            f'{e_n[i, 0] * 1000:.2f}/{e_n[i, 1] * 1000:.2f} mm' for i in range(len(grasps))))
    print(f'node: decomposition {response.time_decomposition:.2f} s, postures '
          f'{response.time_postures:.2f} s, quality {response.time_quality:.2f} s, total '
          f'{response.time_total:.2f} s; service call {service_seconds:.2f} s')
    print(f'wrote {args.png}')
    print(f'demo wall time {time.monotonic() - _IMPORTED:.1f} s (from start-up to the picture)')
    if not response.success:
        if response.result_code in (PLAN_NO_SURFACE, PLAN_NO_GRASP):
            return EXIT_NO_GRASP
        return EXIT_ERROR
    return EXIT_OK


def _progress_enabled(args):
    """Return whether to draw a progress bar (a terminal on stderr, or --progress)."""
    if args.progress is not None:
        return args.progress
    return sys.stderr.isatty()


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message):
        """Print one line and exit with status 2."""
        sys.stderr.write(f'{self.prog}: error: {message} (see {self.prog} --help)\n')
        raise SystemExit(EXIT_USAGE)


def build_parser():
    """Return the argument parser of ``quadgrasp``."""
    parser = _Parser(
        prog='quadgrasp',
        description='Grasp planning for parallel grippers by quadric surface decomposition.',
        epilog='MESH: a mesh file (STL, OBJ, PLY, GLB, ...) in metres (else use --scale) or a '
               'built-in object name (quadgrasp objects). Exit status: 0 ok, 1 error, '
               '2 usage, 3 no grasp found for some mesh.')
    parser.add_argument('--debug', action='store_true',
                        help='show the traceback of an unexpected internal error')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=_Parser)
    sub.required = True

    def add_common(p):
        p.add_argument('--scale', type=float, default=1.0, metavar='S',
                       help='multiply coordinates by S to get metres (0.001 for millimetres)')
        p.add_argument('--json', metavar='FILE', help='write the result as JSON (- for stdout)')
        p.add_argument('--png', metavar='FILE', help='write a picture (PNG)')
        p.add_argument('--progress', dest='progress', action='store_true', default=None,
                       help='always draw the progress bar on stderr')
        p.add_argument('--no-progress', dest='progress', action='store_false',
                       help='never draw the progress bar')

    segment = sub.add_parser('segment', help='decompose a mesh into quadric surface regions',
                             description='Decompose a mesh into quadric regions (no planning).')
    segment.add_argument('mesh', metavar='MESH')
    add_common(segment)
    segment.set_defaults(func=cmd_segment)

    plan = sub.add_parser('plan', help='plan ranked grasps for one or more meshes',
                          description='Plan ranked parallel-gripper grasps. With several '
                          'meshes, --png FILE writes FILE_<mesh name>.png per mesh and --json '
                          'one document with a result per mesh.')
    plan.add_argument('mesh', metavar='MESH', nargs='+')
    plan.add_argument('--gripper', default='robotiq_2f85', metavar='PRESET|YAML',
                      help='gripper preset name or YAML file (default robotiq_2f85)')
    plan.add_argument('--top', type=int, default=10, metavar='N',
                      help='number of grasps per mesh (default 10; the picture shows up to 5)')
    plan.add_argument('--min-quality', type=float, default=None, metavar='Q',
                      help='smallest quality (epsilon) returned')
    plan.add_argument('--timeout', type=float, default=None, metavar='T',
                      help='time budget per mesh, seconds')
    add_common(plan)
    plan.set_defaults(func=cmd_plan)

    demo = sub.add_parser('demo', help='run the ROS node in-process on a built-in object',
                          description='Start the grasp_planner node in-process, publish a '
                          'built-in object on its mesh topic, call plan_grasps through a '
                          'client, print the ranked grasps and write a picture.')
    demo.add_argument('--object', default=DEFAULT_DEMO_OBJECT, metavar='NAME',
                      help=f'built-in object (default {DEFAULT_DEMO_OBJECT})')
    demo.add_argument('--gripper', default=None, metavar='PRESET|YAML',
                      help="gripper preset or YAML file (default: the node's parameter)")
    demo.add_argument('--top', type=int, default=5, metavar='N',
                      help='number of grasps asked for (default 5)')
    demo.add_argument('--png', default=DEFAULT_DEMO_PNG, metavar='FILE',
                      help=f'picture to write (default {DEFAULT_DEMO_PNG})')
    demo.add_argument('--timeout', type=float, default=120.0, metavar='T',
                      help='seconds to wait for the answer (default 120)')
    demo.add_argument('--progress', dest='progress', action='store_true', default=None,
                      help='always draw the progress bar on stderr')
    demo.add_argument('--no-progress', dest='progress', action='store_false',
                      help='never draw the progress bar')
    demo.set_defaults(func=cmd_demo)

    objects = sub.add_parser('objects', help='list the built-in objects and gripper presets')
    objects.set_defaults(func=cmd_objects)
    return parser


def main(argv=None):
    """Run the ``quadgrasp`` command with ``argv`` (default ``sys.argv[1:]``); return status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code) if isinstance(exit_.code, int) else EXIT_USAGE
    try:
        return args.func(args)
    except CliError as error:
        # One line, whatever the underlying message (YAML errors span several).
        print(f'quadgrasp {args.command}: error: {" ".join(str(error).split())}',
              file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f'quadgrasp {args.command}: interrupted', file=sys.stderr)
        return 130
    except Exception as error:  # a bug, not bad input: one line unless --debug
        if args.debug:
            raise
        first = (str(error).strip().splitlines() or [''])[0]
        print(f'quadgrasp {args.command}: internal error: {type(error).__name__}: {first} '
              f'(run with --debug for the traceback and report it)', file=sys.stderr)
        return EXIT_ERROR


if __name__ == '__main__':
    sys.exit(main())
