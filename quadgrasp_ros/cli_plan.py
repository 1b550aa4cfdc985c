"""The offline subcommands ``quadgrasp segment`` and ``quadgrasp plan`` (no ROS imported)."""

import json
import math
import sys
import time

import numpy as np
from quadgrasp_core.errors import deadline_scope, PlanningTimeout
from quadgrasp_core.grasping.metrics import METRICS
from quadgrasp_ros.cli_cloud import cmd_plan_cloud, cmd_segment_cloud, is_cloud_input
from quadgrasp_ros.cli_io import check_writable, CliError
from quadgrasp_ros.cli_io import load_gripper_option, load_mesh, Outputs, planned_grasp_table
from quadgrasp_ros.cli_io import plural, png_paths
from quadgrasp_ros.cli_io import prepare_object, print_written, Progress, progress_enabled
from quadgrasp_ros.cli_io import region_table, time_left, timeout_message, warn_scale, Watchdog
from quadgrasp_ros.cli_json import input_face_labels, JSON_VERSION
from quadgrasp_ros.cli_parser import EXIT_NO_GRASP, EXIT_OK


def render_decomposition(decomposition, grasps=None, gripper=None, title='', subtitle='',
                         max_grasps=None, note='', support_plane=None):
    """Return a figure of the cleaned mesh coloured by region type, with grasps."""
    from quadgrasp_core.presentation import rendering
    clean = decomposition.mesh
    region_types = np.array([int(r.surface_type) for r in decomposition.regions],
                            dtype=np.int64)
    options = {}
    if max_grasps is not None:
        options['max_grasps'] = max_grasps
    return rendering.render_figure(
        clean.vertices, clean.faces, face_labels=decomposition.face_labels,
        region_types=region_types, grasps=grasps, gripper=gripper, title=title,
        subtitle=subtitle, note=note, support_plane=support_plane, **options)


def cmd_segment(args):
    """Run ``quadgrasp segment``; return the exit status."""
    if is_cloud_input([args.mesh]):
        return cmd_segment_cloud(args)
    from quadgrasp_core.serving.records import json_mapping, mesh_json, region_json
    check_writable(args.json, args.png)
    mesh = load_mesh(args.mesh, args.scale)
    warn_scale(mesh)
    progress = Progress(2 if args.png else 1, progress_enabled(args))
    try:
        progress.stage(f'{mesh.name}: decomposing')
        decomposition = prepare_object(mesh).decomposition
        progress.advance()
        outputs = Outputs()
        if args.png:
            progress.stage(f'{mesh.name}: rendering')
            counts = {}
            for region in decomposition.regions:
                counts[region.surface_type] = counts.get(region.surface_type, 0) + 1
            subtitle = (f'{len(decomposition.mesh.faces)} faces, {len(decomposition.regions)} '
                        f'regions; decomposition {decomposition.timings.get("total", 0.0):.2f} s'
                        if 'total' in decomposition.timings else
                        f'{len(decomposition.mesh.faces)} faces, '
                        f'{plural(len(decomposition.regions), "region")}')
            outputs.add_figure(args.png, render_decomposition(
                decomposition, title=f'{mesh.name}: surface decomposition',
                subtitle=subtitle))
            progress.advance()
    finally:
        progress.close()
    if args.json:
        document = {
            'format': 'quadgrasp-segment',
            'version': JSON_VERSION,
            'mesh': mesh_json(mesh, decomposition),
            'regions': [region_json(r) for r in decomposition.regions],
            'face_labels': input_face_labels(decomposition, len(mesh.faces)).tolist(),
            'timings': json_mapping(decomposition.timings),
        }
        outputs.add_text(args.json, json.dumps(document, indent=1, allow_nan=False) + '\n')
    outputs.commit()
    if args.json != '-':
        print(f'{mesh.name} ({mesh.source}): {len(decomposition.mesh.faces)} faces, '
              f'{plural(len(decomposition.regions), "region")}')
        sys.stdout.write(region_table(decomposition))
        print_written((args.json, args.png))
    return EXIT_OK


def no_grasp_message(result, gripper, params):
    """Return why a plan found no grasp (the core's explanation, as the node gives it)."""
    from quadgrasp_core.grasping.rejections import no_grasp_explanation
    from quadgrasp_core.grasping.rejections import no_surface_explanation
    if not result.counts.get('surfaces_graspable', 0):
        return no_surface_explanation(result.graspable.regions, params.surface_types,
                                      params.max_curvature)
    return no_grasp_explanation(result.counts, gripper.max_opening, params.max_curvature,
                                params.min_quality)


def plan_summary(result, gripper, params, decomposition_seconds):
    """
    Return ``(message, timings)`` of a plan: the grasp count or why there is none.

    The timings are the plan's with the decomposition (which ran before ``plan_grasps``)
    counted in.
    """
    message = (plural(len(result.grasps), 'grasp') if result.grasps
               else no_grasp_message(result, gripper, params))
    timings = dict(result.timings)
    timings['decomposition'] = decomposition_seconds
    timings['total'] = decomposition_seconds + float(result.timings.get('total', 0.0))
    return message, timings


def _numbers(text, count, option):
    """Return ``count`` floats of a comma-separated option value, CliError otherwise."""
    try:
        values = [float(part) for part in str(text).split(',')]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise CliError(f'{option} must be {count} finite numbers separated by commas, got '
                       f'{text!r}')
    return values


def simulate_plan(mesh, result, gripper, args, progress, tag):
    """Return the simulation result of every grasp with ``--simulate`` (else None)."""
    if not args.simulate or not result.grasps:
        return None
    from quadgrasp_core.errors import QuadgraspError
    try:
        from quadgrasp_core.simulation import Protocol, simulate_grasps
    except ImportError as error:
        raise CliError(f'--simulate needs mujoco and coacd (scripts/setup.sh installs them): '
                       f'{error}') from error
    progress.stage(f'{tag}: simulating {len(result.grasps)} grasps')
    protocol = Protocol(clearance=gripper.pregrasp_clearance,
                        pad_model=args.pad_model)

    def simulate(grasps, force):
        return simulate_grasps(
            mesh.vertices, mesh.faces, gripper, grasps, mass=result.mass,
            center_of_mass=result.center_of_mass, trials=args.trials, seed=0,
            friction=gripper.friction_coefficient, grip_force=force, protocol=protocol)
    try:
        if args.grip_force != AUTO_GRIP_FORCE:
            return simulate(result.grasps, gripper.grip_force)
        # --grip-force auto: each grasp closes with its own recommended force.
        return [simulation for grasp in result.grasps
                for simulation in simulate([grasp], grasp.recommended_grip_force)]
    except QuadgraspError as error:
        raise CliError(f'mesh {mesh.source}: simulation failed: {error}') from error


def support_plane_option(args, mesh=None):
    """
    Return the scene's ``SupportPlane`` of ``--support-plane`` (for ``mesh``), or None.

    ``lowest``: the plane through ``mesh``'s lowest vertex, normal +z (None without a mesh);
    a, b, c, d: that plane; absent: None.
    """
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core import scene
    plane = getattr(args, 'support_plane', None)
    try:
        if plane == 'lowest':
            return None if mesh is None else scene.lowest_support_plane(mesh.vertices)
        if plane is not None:
            return scene.support_plane_from_coefficients(_numbers(plane, 4, '--support-plane'))
    except QuadgraspError as error:
        raise CliError(f'bad planning option: {error}') from error
    return None


#: ``--grip-force auto``: the planner chooses the force per grasp (``PlanParams.auto_grip_force``).
AUTO_GRIP_FORCE = 'auto'


def fixed_grip_force(args):
    """
    Return ``--grip-force`` in newtons, or None when it is not given or ``auto``.

    Raises CliError for anything but a finite number of newtons > 0 or ``auto``.
    """
    value = getattr(args, 'grip_force', None)
    if value is None or value == AUTO_GRIP_FORCE:
        return None
    try:
        force = float(value)
    except (TypeError, ValueError):
        force = math.nan
    if not (math.isfinite(force) and force > 0.0):
        raise CliError('--grip-force must be a finite number of newtons > 0 or '
                       f"'{AUTO_GRIP_FORCE}', got {value}")
    return force


def plan_params_option(args):
    """Return the core PlanParams of the command line's options (settings only)."""
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.grasping.params import PlanParams
    values = {'max_grasps': args.top,
              'auto_grip_force': getattr(args, 'grip_force', None) == AUTO_GRIP_FORCE}
    if args.min_quality is not None:
        values['min_quality'] = args.min_quality
    try:
        if getattr(args, 'approach', None) is not None:
            values['approach_direction'] = _numbers(args.approach, 3, '--approach')
        for option, field in (('max_approach_angle', 'max_approach_angle'), ('mass', 'mass'),
                              ('density', 'density'), ('metric', 'metric'),
                              ('safety_factor', 'safety_factor'),
                              ('contact_depth', 'contact_depth')):
            if getattr(args, option, None) is not None:
                values[field] = getattr(args, option)
        return PlanParams(**values)
    except (QuadgraspError, TypeError, ValueError) as error:
        raise CliError(f'bad planning option: {error}') from error


def check_plan_options(args):
    """Raise CliError for shared planning options out of range (``add_plan_options``)."""
    if args.top < 1:
        raise CliError(f'--top must be >= 1, got {args.top}')
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CliError(f'--timeout must be a finite number of seconds > 0, got {args.timeout}')
    if args.min_quality is not None and not (math.isfinite(args.min_quality)
                                             and args.min_quality >= 0):
        raise CliError(f'--min-quality must be finite and >= 0, got {args.min_quality}')
    if args.metric is not None and args.metric not in METRICS:
        raise CliError(f'--metric: no ranking metric {args.metric!r}; the metrics are '
                       f'{", ".join(METRICS.names())}')
    fixed_grip_force(args)  # raises CliError for a value other than newtons > 0 or auto


def cmd_plan(args):
    """
    Run ``quadgrasp plan``; return the exit status.

    A reader step (every input read before any work, so a bad file fails fast), a plan step
    per input and an output step. ``--timeout T`` gives every mesh T seconds: the first from
    ``args.started`` (when ``cli.main`` began: the imports and the reading of all the files
    included), each other from the end of the one before, so k meshes end within about k T.
    The steps run under a ``Watchdog``; a budget that runs out is an error (exit status 1,
    one line saying so).
    """
    check_plan_options(args)
    started = getattr(args, 'started', None) or time.perf_counter()
    watchdog = Watchdog()
    watchdog.deadline(args.timeout, started, 'reading the input')
    try:
        return watchdog.run(lambda: _plan_command(args, watchdog, started))
    except PlanningTimeout as error:  # the watchdog's: a step did not stop by itself
        raise CliError(timeout_message(watchdog.label, watchdog.current, error)) from error


def _plan_command(args, watchdog, started):
    """Run the steps of ``plan`` in the watchdog's worker thread; return the exit status."""
    gripper = load_gripper_option(args.gripper)
    if fixed_grip_force(args) is not None:
        from quadgrasp_core.errors import QuadgraspError
        try:
            gripper = gripper.with_overrides(grip_force=fixed_grip_force(args))
        except QuadgraspError as error:
            raise CliError(f'--grip-force: {error}') from error
    if args.simulate and args.trials < 1:
        raise CliError(f'--trials must be >= 1, got {args.trials}')
    if is_cloud_input(args.mesh):
        return cmd_plan_cloud(args, gripper, plan_params_option(args),
                              support_plane_option(args))
    # Every input is read before any work, so a bad file fails fast.
    meshes = [load_mesh(spec, args.scale) for spec in args.mesh]
    pngs = png_paths(args.png, meshes)
    check_writable(args.json, *pngs)
    params = plan_params_option(args)  # checks the options once, before any work
    support_plane_option(args)
    for mesh in meshes:
        warn_scale(mesh)
    steps_per_mesh = 3 if args.png else 2
    progress = Progress(steps_per_mesh * len(meshes), progress_enabled(args))
    outputs = Outputs()
    results = []
    clock = started  # the first mesh's budget counts from the start of the command
    try:
        for index, mesh in enumerate(meshes):
            tag = f'[{index + 1}/{len(meshes)}] {mesh.name}' if len(meshes) > 1 else mesh.name
            deadline = watchdog.deadline(args.timeout, clock or time.perf_counter(),
                                         f'mesh {mesh.source}')
            decomposition, result, plane, decomposition_seconds = plan_mesh(
                mesh, gripper, params, args, deadline, progress, tag)
            watchdog.clear()  # the outputs come after the budget
            grasps = list(result.grasps)
            # The planner plans on the prepared object: account for its decomposition here.
            message, timings = plan_summary(result, gripper, params, decomposition_seconds)
            simulations = simulate_plan(mesh, result, gripper, args, progress, tag)
            results.append((mesh, decomposition, result, message, timings, simulations, plane))
            if pngs[index]:
                progress.stage(f'{tag}: rendering')
                subtitle = (f'{len(decomposition.mesh.faces)} faces, '
                            f'{plural(len(decomposition.regions), "region")}, '
                            f'{plural(len(grasps), "grasp")} '
                            f'for {gripper.name}; decomposed and planned in '
                            f'{timings["total"]:.2f} s')
                outputs.add_figure(pngs[index], render_decomposition(
                    decomposition, grasps, gripper,
                    title=f'{mesh.name}: top grasps', subtitle=subtitle,
                    max_grasps=min(args.top, 5), note='' if grasps else message,
                    support_plane=plane))
                progress.advance()
            clock = None  # the next mesh's budget starts when its work does
    finally:
        progress.close()
    return write_plan_outputs(args, gripper, results, outputs, pngs)


def plan_mesh(mesh, gripper, params, args, deadline, progress, tag):
    """
    Return ``(decomposition, PlanResult, support plane, decomposition seconds)`` of one mesh.

    The decomposition and the planning run under ``deadline`` (None: no budget), ambient for
    the stages' own checks; a budget that runs out is a CliError saying so.
    """
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.grasping.planner import plan_grasps
    from quadgrasp_core.scene import Scene
    try:
        with deadline_scope(deadline):
            progress.stage(f'{tag}: decomposing')
            started = time.perf_counter()
            graspable = prepare_object(mesh)
            decomposition_seconds = time.perf_counter() - started
            progress.advance()
            progress.stage(f'{tag}: planning')
            plane = support_plane_option(args, mesh)
            result = plan_grasps(Scene.of(graspable, plane), gripper, params=params,
                                 timeout=time_left(deadline, 'planning'))
    except PlanningTimeout as error:
        raise CliError(timeout_message(f'mesh {mesh.source}', deadline, error)) from error
    except QuadgraspError as error:
        raise CliError(f'mesh {mesh.source}: {error}') from error
    progress.advance()
    return graspable.decomposition, result, plane, decomposition_seconds


def write_plan_outputs(args, gripper, results, outputs, pngs):
    """Write the JSON and pictures of ``plan``, print its summary; return the exit status."""
    from quadgrasp_core.serving.records import gripper_json, plan_document, plan_result_json
    if args.json:
        document = plan_document(
            gripper_json(gripper), {'top': args.top, 'min_quality': args.min_quality,
                                    'timeout': args.timeout, 'scale': args.scale},
            [plan_result_json(*entry) for entry in results])
        outputs.add_text(args.json, json.dumps(document, indent=1, allow_nan=False) + '\n')
    outputs.commit()
    if args.json != '-':
        for mesh, decomposition, result, message, timings, simulations, _ in results:
            print(f'{mesh.name} ({mesh.source}): {plural(len(decomposition.regions), "region")}, '
                  f'{message} [{gripper.name}, {timings["total"]:.2f} s]')
            if result.grasps:
                sys.stdout.write(planned_grasp_table(result.grasps))
                grip = ('auto' if args.grip_force == AUTO_GRIP_FORCE
                        else f'{gripper.grip_force:g} N')
                print('weight: ' + '; '.join(
                    f'#{g.rank} needs {g.min_grip_force:.2f} N, close with '
                    f'{g.recommended_grip_force:.2f} N (margin {g.weight_margin:.1f})'
                    for g in result.grasps) + f' [mass {result.mass * 1000:.0f} g, grip '
                    f'{grip}]')
            if result.warning:
                print(f'warning: {result.warning}', file=sys.stderr)
            if simulations:
                print(f'simulated ({args.trials} trials each): ' + '; '.join(
                    f'#{g.rank} {sim.success_rate:.0%}' + (
                        '' if not sim.reasons or sim.success_rate == 1.0 else
                        ' (' + ', '.join(f'{k} {v}' for k, v in sorted(sim.reasons.items())
                                         if k != 'success') + ')')
                    for g, sim in zip(result.grasps, simulations)))
        print_written([args.json] + pngs)
    if any(not entry[2].grasps for entry in results):
        return EXIT_NO_GRASP
    return EXIT_OK
