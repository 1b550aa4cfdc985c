"""
The ``quadgrasp simulate`` subcommand: check planned grasps in MuJoCo (no ROS imports).

::

    quadgrasp simulate MESH --grasps PLAN.json [--trials N] [--friction MU] [--force N]
                       [--mass KG] [--density KG_M3] [--seed S] [--clearance M] [--json FILE]
                       [--png FILE] [--scale S]

PLAN.json is the output of ``quadgrasp plan --json`` (format ``quadgrasp-plan``, version 1).
Its gripper is used, and the grasps of the result whose mesh matches MESH (by source path or
name; the only result when there is one). The output JSON has the format
``quadgrasp-simulate``, version 1: the gripper, the settings, and per grasp its rank, success
rate, reasons and slip (``SimulationResult.to_dict``). Errors raise ``SimulateError`` with a
one-line message; the caller maps it to ``quadgrasp simulate: error: ...`` and exit status 1.
"""

import json
import math
import os
import sys

import numpy as np
from quadgrasp_ros.cli_io import CliError, load_mesh, print_written

#: Version of the JSON document written.
JSON_VERSION = 1


class SimulateError(CliError):
    """A bad input of ``quadgrasp simulate``, reported as one line (exit status 1)."""


def _load_mesh(path, scale):
    """Return (vertices, faces) of MESH: the CLI's loader (files and built-in objects)."""
    mesh = load_mesh(path, scale)
    return mesh.vertices, mesh.faces


def _quaternion_matrix(q):
    x, y, z, w = (float(v) for v in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(norm) and norm > 1e-9):
        raise SimulateError(f'grasp quaternion_xyzw {list(q)} is not a unit quaternion')
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def load_plan(path, mesh_path):
    """
    Return ``(gripper, grasps)`` of a plan document for the given mesh.

    Parameters
    ----------
    path : str
        The PLAN.json file.
    mesh_path : str
        The MESH argument (matched against each result's mesh source and name).

    Returns
    -------
    gripper : Gripper
    grasps : list of dict
        Each with ``rank``, ``position`` (3,) m, ``rotation`` (3, 3), ``opening_width`` m,
        ``torsional_length`` (the mean e_n of its contacts, metres, or None), ``quality``.

    """
    from quadgrasp_core.errors import GripperError
    from quadgrasp_core.gripper import gripper_from_dict
    try:
        with open(path, encoding='utf-8') as stream:
            document = json.load(stream)
    except (OSError, ValueError) as error:
        raise SimulateError(f'cannot read plan {path!r}: {error}') from error
    if not isinstance(document, dict) or document.get('format') != 'quadgrasp-plan':
        raise SimulateError(f'{path!r} is not a quadgrasp plan (quadgrasp plan --json)')
    if document.get('version') != 1:
        raise SimulateError(f'plan {path!r} has version {document.get("version")!r}; '
                            'this command reads version 1')
    try:
        gripper = gripper_from_dict(dict(document.get('gripper') or {}))
    except GripperError as error:
        raise SimulateError(f'plan {path!r}: {error}') from error
    entries = document.get('results') or []
    if not entries:
        raise SimulateError(f'plan {path!r} has no results')
    chosen = _match_result(entries, mesh_path)
    if chosen is None:
        names = [str((e.get('mesh') or {}).get('source')) for e in entries]
        raise SimulateError(f'plan {path!r} has no result for mesh {mesh_path!r} '
                            f'(it has {names})')
    grasps = []
    for item in chosen.get('grasps') or []:
        try:
            position = np.asarray(item['position'], dtype=np.float64)
            rotation = _quaternion_matrix(item['quaternion_xyzw'])
            width = float(item['opening_width'])
        except (KeyError, TypeError, ValueError) as error:
            raise SimulateError(f'plan {path!r}: grasp {item.get("rank")!r} lacks a valid '
                                f'position, quaternion_xyzw or opening_width ({error})') from None
        lengths = [c.get('e_n') for c in item.get('contacts') or []
                   if isinstance(c.get('e_n'), (int, float)) and c.get('e_n') > 0]
        grasps.append({'rank': int(item.get('rank', len(grasps) + 1)), 'position': position,
                       'rotation': rotation, 'opening_width': width,
                       'torsional_length': float(np.mean(lengths)) if lengths else None,
                       'quality': item.get('quality')})
    if not grasps:
        raise SimulateError(f'plan {path!r} has no grasp for mesh {mesh_path!r}')
    return gripper, grasps


def _match_result(entries, mesh_path):
    if len(entries) == 1:
        return entries[0]
    wanted = os.path.abspath(mesh_path)
    stem = os.path.splitext(os.path.basename(mesh_path))[0]
    for entry in entries:
        source = str((entry.get('mesh') or {}).get('source', ''))
        if source and os.path.abspath(source) == wanted:
            return entry
    for entry in entries:
        if str((entry.get('mesh') or {}).get('name', '')) == stem:
            return entry
    return None


def _format_table(rows):
    lines = ['rank  success  reasons                          slip mm  slip deg  wall s']
    for rank, result in rows:
        reasons = ', '.join(f'{key} {value}' for key, value in sorted(result.reasons.items()))
        distance = result.mean_slip_distance * 1e3
        angle = math.degrees(result.mean_slip_angle)
        lines.append(f'{rank:>4}  {result.success_rate:>6.0%}   {reasons:<32} '
                     f'{distance:>7.2f}  {angle:>8.2f}  {result.wall_time:>6.2f}')
    return '\n'.join(lines) + '\n'


def cmd_simulate(args):
    """
    Run ``quadgrasp simulate`` and return the exit status (0).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments of ``add_simulate_parser``.

    """
    if args.trials < 1:
        raise SimulateError(f'--trials must be >= 1, got {args.trials}')
    if args.seed < 0:
        raise SimulateError(f'--seed must be >= 0, got {args.seed}')
    for name in ('friction', 'mass'):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise SimulateError(f'--{name} must be a finite number > 0, got {value}')
    for name in ('force', 'density'):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0.0):
            raise SimulateError(f'--{name} must be a finite number > 0, got {value}')
    clearance = getattr(args, 'clearance', None)
    if clearance is not None and not (math.isfinite(clearance) and 0.0 <= clearance < 0.1):
        raise SimulateError(f'--clearance must be in [0, 0.1) m, got {clearance}')
    gripper, grasps = load_plan(args.grasps, args.mesh)
    vertices, faces = _load_mesh(args.mesh, args.scale)
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.simulation import GraspSimulator
    from quadgrasp_core.simulation import Protocol
    pad_model = getattr(args, 'pad_model', 'ellipsoid')
    protocol = (Protocol(pad_model=pad_model) if clearance is None
                else Protocol(clearance=clearance, pad_model=pad_model))
    try:
        simulator = GraspSimulator(vertices, faces, gripper, mass=args.mass,
                                   density=args.density, protocol=protocol,
                                   visual=bool(args.png))
        rows = []
        for index, grasp in enumerate(grasps):
            seed = int(np.random.SeedSequence([args.seed, index]).generate_state(1)[0])
            result = simulator.simulate(grasp['position'], grasp['rotation'],
                                        grasp['opening_width'], trials=args.trials, seed=seed,
                                        friction=args.friction, grip_force=args.force,
                                        torsional_length=grasp['torsional_length'],
                                        keep_snapshots=bool(args.png))
            rows.append((grasp['rank'], result))
    except QuadgraspError as error:
        raise SimulateError(f'mesh {args.mesh}: {error}') from error
    if args.png:
        _write_png(args.png, simulator, rows)
    document = {
        'format': 'quadgrasp-simulate',
        'version': JSON_VERSION,
        'mesh': {'source': args.mesh, 'scale': args.scale, 'faces': int(len(faces)),
                 'mass': simulator.mass_properties.mass,
                 'convex_pieces': len(simulator.pieces.vertices),
                 'decomposition': simulator.pieces.method},
        'gripper': gripper.to_dict(),
        'params': {'trials': args.trials, 'friction': args.friction, 'force': args.force,
                   'mass': args.mass, 'density': args.density, 'seed': args.seed,
                   'clearance': protocol.clearance, 'pad_model': protocol.pad_model},
        'grasps': [dict(rank=rank, **result.to_dict()) for rank, result in rows],
    }
    if args.json:
        text = json.dumps(document, indent=1, allow_nan=False) + '\n'
        if args.json == '-':
            sys.stdout.write(text)
        else:
            try:
                with open(args.json, 'w', encoding='utf-8') as stream:
                    stream.write(text)
            except OSError as error:
                raise SimulateError(f'cannot write {args.json!r}: {error}') from error
    if args.json != '-':
        warnings = sorted({w for _, result in rows for w in result.warnings})
        for warning in warnings:
            print(f'note: {warning}', file=sys.stderr)
        print(f'{os.path.basename(args.mesh)}: {len(rows)} grasps, {args.trials} trials each, '
              f'{gripper.name}, grip force {rows[0][1].grip_force:g} N')
        sys.stdout.write(_format_table(rows))
        print_written((args.json, args.png))
    return 0


def _write_png(path, simulator, rows):
    from PIL import Image
    from quadgrasp_core.simulation import render
    images, captions = [], []
    for rank, result in rows:
        trial = result.trials[0]
        image, method = render.render_state(simulator, trial.snapshot)
        images.append(image)
        captions.append(f'rank {rank}: {trial.reason} ({method})')
    try:
        Image.fromarray(render.tile_images(images, captions)).save(path)
    except OSError as error:
        raise SimulateError(f'cannot write {path!r}: {error}') from error
