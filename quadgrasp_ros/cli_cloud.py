"""
The point-cloud inputs of ``quadgrasp plan`` and ``quadgrasp segment`` (.npy, .pcd, .ply).

``is_cloud_input`` tells a cloud from a mesh argument; ``cmd_plan_cloud`` and
``cmd_segment_cloud`` read the cloud, segment it (support plane, objects), complete and plan
every object or the one asked for, print a table per object and write the JSON (README, "Point
clouds") and the picture (points coloured by object, the plane, the best grasps). The core
is imported inside the commands: ``quadgrasp --help`` imports none of it.
"""

import json
import os
import sys
import time

from quadgrasp_core.errors import PlanningTimeout, QuadgraspError
from quadgrasp_ros.cli_io import check_writable, CliError, Outputs
from quadgrasp_ros.cli_io import planned_grasp_table, plural, print_written
from quadgrasp_ros.cli_parser import EXIT_NO_GRASP, EXIT_OK


def is_cloud_input(specs):
    """
    Return True when every argument is a cloud file, False when none is.

    Raises ``CliError`` for a mix (clouds and meshes are planned by separate runs) and for
    more than one cloud.
    """
    from quadgrasp_core.clouds.files import is_cloud_file
    from quadgrasp_core.errors import CloudError
    kinds = []
    for spec in specs:
        try:
            kinds.append(os.path.isfile(spec) and is_cloud_file(spec))
        except CloudError as error:
            raise CliError(str(error)) from error
    if not any(kinds):
        return False
    if not all(kinds) or len(kinds) > 1:
        raise CliError('give one point cloud per run (a .npy, .pcd or a .ply without faces), '
                       'not several clouds or clouds and meshes together')
    return True


def _numbers(text, count, option):
    try:
        values = [float(v) for v in str(text).split(',')]
    except ValueError:
        values = []
    if len(values) != count:
        raise CliError(f'{option} must be {count} comma-separated numbers, got {text!r}')
    return values


def _read(args):
    from quadgrasp_core.clouds.files import read_cloud
    from quadgrasp_core.clouds.segmentation import SegmentationParams
    values = {}
    if args.voxel_size is not None:
        values['voxel_size'] = args.voxel_size
    if args.min_object_points is not None:
        values['min_object_points'] = args.min_object_points
    try:
        segmentation = SegmentationParams(**values)
        cloud = read_cloud(args.mesh if isinstance(args.mesh, str) else args.mesh[0],
                           _numbers(args.viewpoint, 3, '--viewpoint'))
    except QuadgraspError as error:
        raise CliError(str(error)) from error
    return cloud, segmentation


def _selection(text):
    if text == 'all':
        return 'all'
    if text.lstrip('-').isdigit():
        return int(text)
    return _numbers(text, 3, '--object')


def cmd_plan_cloud(args, gripper, params, support):
    """
    Run ``quadgrasp plan CLOUD``; return the exit status.

    ``--timeout`` counts from the start of the command (``args.started``): reading the cloud,
    segmentation, completion and planning all fall within it.
    """
    from quadgrasp_core.clouds.planning import plan_cloud
    from quadgrasp_core.serving.records import cloud_plan_document, gripper_json
    started = getattr(args, 'started', None) or time.perf_counter()
    cloud, segmentation = _read(args)
    check_writable(args.json, args.png)
    selection = _selection(args.object)
    timeout = None if args.timeout is None else max(
        args.timeout - (time.perf_counter() - started), 1e-3)
    try:
        planned = plan_cloud(cloud, gripper, params, segmentation, selection=selection,
                             support=support, timeout=timeout)
    except PlanningTimeout as error:
        raise CliError(f'cloud {args.mesh[0]}: planning timed out ({error}); raise --timeout')\
            from error
    except QuadgraspError as error:
        raise CliError(f'cloud {args.mesh[0]}: {error}') from error
    messages = [_message(plan) for plan in planned.plans]
    outputs = Outputs()
    if args.png:
        from quadgrasp_core.presentation.cloud_rendering import render_cloud_figure
        outputs.add_figure(args.png, render_cloud_figure(
            planned.segmented, planned.plans, gripper,
            title=f'{os.path.basename(args.mesh[0])}: objects and best grasps'))
    if args.json:
        document = cloud_plan_document(
            gripper_json(gripper), {'top': args.top, 'min_quality': args.min_quality,
                                    'timeout': args.timeout, 'object': str(args.object)},
            planned, messages)
        outputs.add_text(args.json, json.dumps(document, indent=1, allow_nan=False) + '\n')
    outputs.commit()
    if args.json != '-':
        _print_scene(args.mesh[0], planned.segmented, planned.timings['total'])
        for plan, message in zip(planned.plans, messages):
            item = plan.object
            print(f'object {item.id}: {item.points.shape[0]} points at '
                  f'{_xyz(item.centroid)}, {message}')
            if plan.grasps:
                sys.stdout.write(planned_grasp_table(plan.grasps))
                print('observed contact: ' + ', '.join(
                    f'#{g.rank} {o:.0%}' for g, o in zip(plan.grasps, plan.observed)))
        print_written((args.json, args.png))
    return EXIT_OK if all(plan.grasps for plan in planned.plans) else EXIT_NO_GRASP


def cmd_segment_cloud(args):
    """Run ``quadgrasp segment CLOUD``; return the exit status."""
    from quadgrasp_core.clouds.segmentation import segment_cloud
    from quadgrasp_core.serving.records import json_mapping, json_vector
    cloud, segmentation = _read(args)
    check_writable(args.json, args.png)
    try:
        segmented = segment_cloud(cloud, segmentation)
    except QuadgraspError as error:
        raise CliError(f'cloud {args.mesh}: {error}') from error
    outputs = Outputs()
    if args.png:
        from quadgrasp_core.presentation.cloud_rendering import render_cloud_figure
        outputs.add_figure(args.png, render_cloud_figure(
            segmented, [], None, title=f'{os.path.basename(args.mesh)}: segmentation'))
    if args.json:
        document = {
            'format': 'quadgrasp-segment', 'version': 2, 'input': 'cloud',
            'scene': {'support_plane': json_vector(segmented.support.coefficients),
                      'viewpoint': json_vector(segmented.cloud.viewpoint),
                      'objects': len(segmented.objects),
                      'points': json_mapping(segmented.counts),
                      'timings': json_mapping(segmented.timings)},
            'objects': [{'id': int(o.id), 'centroid': json_vector(o.centroid),
                         'bounds': [json_vector(row) for row in o.bounds],
                         'points': int(len(o.points))} for o in segmented.objects],
        }
        outputs.add_text(args.json, json.dumps(document, indent=1, allow_nan=False) + '\n')
    outputs.commit()
    if args.json != '-':
        _print_scene(args.mesh, segmented, segmented.timings['total'])
        for item in segmented.objects:
            print(f'object {item.id}: {item.points.shape[0]} points at {_xyz(item.centroid)}, '
                  f'size {_xyz(item.bounds[1] - item.bounds[0])}')
        print_written((args.json, args.png))
    return EXIT_OK


def cmd_scene(args):
    """Run ``quadgrasp scene``; return the exit status."""
    from quadgrasp_core.clouds.files import write_npy, write_pcd
    from quadgrasp_core.clouds.synthetic import render_scene
    from quadgrasp_core.presentation.shapes import builtin_object
    names = [name.strip() for name in args.objects.split(',') if name.strip()]
    if not 1 <= len(names) <= 5:
        raise CliError(f'--objects takes 1 to 5 built-in objects, got {len(names)}')
    suffix = os.path.splitext(args.out)[1].lower()
    if suffix not in ('.npy', '.pcd'):
        raise CliError(f'{args.out}: write a .npy or .pcd cloud')
    try:
        objects = [(name, *builtin_object(name)) for name in names]
        scene = render_scene(objects, seed=args.seed)
    except QuadgraspError as error:
        raise CliError(str(error)) from error
    check_writable(args.out)
    (write_npy if suffix == '.npy' else write_pcd)(args.out, scene.points)
    returns = int((scene.labels >= 0).sum())
    a, b, c, d = scene.support_plane
    print(f'{args.out}: {scene.points.shape[1]} x {scene.points.shape[0]} cloud, {returns} '
          f'returns, objects {", ".join(names)}; table {a:.3f} x + {b:.3f} y + {c:.3f} z + '
          f'{d:.3f} = 0 in the camera frame')
    return EXIT_OK


def _print_scene(path, segmented, seconds):
    a, b, c, d = segmented.support.coefficients
    print(f'{path}: {segmented.counts["input"]} points ({segmented.counts["dropped"]} without '
          f'return), support plane {a:.3f} x + {b:.3f} y + {c:.3f} z + {d:.3f} = 0, '
          f'{plural(len(segmented.objects), "object")} [{seconds:.2f} s]')


def _message(plan):
    if plan.error:
        return f'no grasp: {plan.error}'
    if plan.grasps:
        return plural(len(plan.grasps), 'grasp')
    counts = plan.result.counts
    return (f'no grasp ({counts.get("candidates_generated", 0)} candidates, '
            f'{counts.get("rejected_collision", 0)} collide, '
            f'{counts.get("rejected_obstacle", 0)} meet a neighbour)')


def _xyz(vector):
    return '(' + ', '.join(f'{v:.3f}' for v in vector) + ') m'
