"""
The command line of ``quadgrasp``: every subcommand's arguments and the exit statuses.

``build_parser`` names each subcommand's function as ``'module:function'`` (``args.func``);
``cli.main`` imports that module only when the command runs, so ``quadgrasp --help`` and a
usage error import nothing but this module and argparse (docs/cli_startup.md). No numpy, no
core import here: the choices that live in the core (metric names, presets) are checked by
the commands.
"""

import argparse
import os
import sys

#: Exit status of a run that found grasps for every mesh.
EXIT_OK = 0
#: Exit status of an error (bad file, bad gripper, bad value); nothing is written.
EXIT_ERROR = 1
#: Exit status of bad command-line usage (argparse's convention).
EXIT_USAGE = 2
#: Exit status when planning ran but some mesh got no grasp.
EXIT_NO_GRASP = 3
#: Exit status of a run stopped by SIGINT (128 + 2, the shells' convention).
EXIT_INTERRUPTED = 130


class CliError(Exception):
    """An error reported as one line on stderr with exit status 1."""


#: Default picture of ``quadgrasp demo`` (relative to the working directory).
DEFAULT_DEMO_PNG = os.path.join('out', 'demo.png')
#: Default built-in object of ``quadgrasp demo``.
DEFAULT_DEMO_OBJECT = 'duck'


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
               'built-in object name (quadgrasp objects). CLOUD: a point cloud (.npy (n, 3) or '
               '(h, w, 3), .pcd, or .ply without faces) in metres in the sensor frame (see '
               '--viewpoint); its support plane and objects are found. Exit status: 0 ok, '
               '1 error, 2 usage, 3 no grasp found for some mesh or object.')
    parser.add_argument('--debug', action='store_true',
                        help='show the traceback of an unexpected internal error')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=_Parser)
    sub.required = True

    def add_common(p):
        p.add_argument('--scale', type=float, default=1.0, metavar='S',
                       help='multiply coordinates by S to get metres (0.001 for millimetres)')
        p.add_argument('--json', metavar='FILE', help='write the result as JSON (- for stdout)')
        p.add_argument('--png', metavar='FILE', help='write a picture (PNG)')
        add_progress_options(p)

    segment = sub.add_parser('segment', help='decompose a mesh into quadric surface regions',
                             description='Decompose a mesh into quadric regions (no planning).')
    segment.add_argument('mesh', metavar='MESH|CLOUD')
    add_common(segment)
    add_cloud_options(segment, plan=False)
    segment.set_defaults(func='quadgrasp_ros.cli_plan:cmd_segment')

    plan = sub.add_parser('plan', help='plan ranked grasps for one or more meshes',
                          description='Plan ranked parallel-gripper grasps. With several '
                          'meshes, --png FILE writes FILE_<mesh name>.png per mesh and --json '
                          'one document with a result per mesh.')
    plan.add_argument('mesh', metavar='MESH|CLOUD', nargs='+')
    plan.add_argument('--gripper', default='robotiq_2f85', metavar='PRESET|YAML',
                      help='gripper preset name or YAML file (default robotiq_2f85)')
    plan.add_argument('--top', type=int, default=10, metavar='N',
                      help='number of grasps per mesh (default 10; the picture shows up to 5)')
    add_plan_options(plan, what='mesh')
    plan.add_argument('--simulate', action='store_true',
                      help='check every returned grasp in MuJoCo and add the result to it')
    plan.add_argument('--trials', type=int, default=3, metavar='N',
                      help='simulated trials per grasp with --simulate (default 3)')
    add_pad_model_option(plan)
    add_common(plan)
    add_cloud_options(plan)
    plan.set_defaults(func='quadgrasp_ros.cli_plan:cmd_plan')

    simulate = add_simulate_parser(sub)
    add_progress_options(simulate)

    add_batch_parser(sub)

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
    add_progress_options(demo)
    demo.set_defaults(func='quadgrasp_ros.cli_demo:cmd_demo')

    add_scene_parser(sub)

    objects = sub.add_parser('objects', help='list the built-in objects and gripper presets')
    objects.set_defaults(func='quadgrasp_ros.cli_objects:cmd_objects')
    return parser


def add_progress_options(parser):
    """Add ``--progress`` / ``--no-progress`` (``args.progress``: True, False or None)."""
    parser.add_argument('--progress', dest='progress', action='store_true', default=None,
                        help='always draw the progress bar on stderr')
    parser.add_argument('--no-progress', dest='progress', action='store_false',
                        help='never draw the progress bar')


def add_plan_options(parser, what='plan', mass=True):
    """
    Add the planning options that ``plan`` and ``batch`` share to an argparse parser.

    ``what`` names the unit of the time budget in the help; ``mass``: offer ``--mass`` (one
    value fits one object, not a catalogue).
    """
    parser.add_argument('--min-quality', type=float, default=None, metavar='Q',
                        help='smallest quality (epsilon) returned')
    parser.add_argument('--timeout', type=float, default=None, metavar='T',
                        help=f'time budget per {what}, seconds, reading and decomposition '
                        'included')
    parser.add_argument('--support-plane', default=None, metavar='A,B,C,D|lowest',
                        help='plane the object stands on, a x + b y + c z + d = 0 in the mesh '
                        'frame (normal into free space), or "lowest": horizontal through the '
                        'lowest vertex, normal +z')
    parser.add_argument('--approach', default=None, metavar='X,Y,Z',
                        help='preferred approach direction (palm towards object), mesh frame')
    parser.add_argument('--max-approach-angle', type=float, default=None, metavar='RAD',
                        help='largest angle between approach axis and --approach, radians')
    if mass:
        parser.add_argument('--mass', type=float, default=None, metavar='KG',
                            help='object mass (default: closed volume x density)')
    parser.add_argument('--density', type=float, default=None, metavar='KG_M3',
                        help=('density that gives the mass when --mass is not given'
                              if mass else 'density that gives each mass') + ' (default 500)')
    parser.add_argument('--grip-force', default=None, metavar='N|auto',
                        help="force per finger the robot closes with (default: the gripper's); "
                        "'auto': the planner chooses it per grasp, up to the gripper's "
                        'max_grip_force')
    parser.add_argument('--safety-factor', type=float, default=None, metavar='F',
                        help='factor of safety on the load (default 1.5): grasps need at most '
                        'the grip force / F and are recommended F times what they need')
    parser.add_argument('--contact-depth', default=None, choices=('fixed', 'force'),
                        help="pad depth: fixed (the gripper's indentation_depth, default) or "
                        'force (each pad pressed only until it carries the grip force)')
    parser.add_argument('--metric', default=None, metavar='NAME',
                        help="ranking metric by name (default: the planner's; a name it does "
                        'not know is an error that lists them)')


def add_cloud_options(parser, plan=True):
    """Add the options of cloud inputs to a ``plan`` or ``segment`` parser."""
    parser.add_argument('--viewpoint', default='0,0,0', metavar='X,Y,Z',
                        help='CLOUD input: the sensor origin in the cloud frame, metres '
                        '(default 0,0,0: a camera-frame cloud)')
    parser.add_argument('--voxel-size', type=float, default=None, metavar='M',
                        help='CLOUD input: voxel grid edge, metres (default 0.004)')
    parser.add_argument('--min-object-points', type=int, default=None, metavar='N',
                        help='CLOUD input: fewest points of an object after the voxel grid '
                        '(default 40)')
    if plan:
        parser.add_argument('--object', default='all', metavar='ID|X,Y,Z',
                            help='CLOUD input: plan for object ID (0 = nearest the sensor), '
                            'the object nearest the point X,Y,Z, or all (default)')


def add_scene_parser(sub):
    """Add ``quadgrasp scene``: render a table scene of built-in objects as a cloud file."""
    scene = sub.add_parser(
        'scene', help='render a depth-camera cloud of built-in objects on a table',
        description='Lay built-in objects out on a table in resting poses, render a 640 x 480 '
        'depth image (Kinect-like noise and dropouts) and write the organised cloud in the '
        'camera optical frame (viewpoint 0,0,0): a cloud to try "quadgrasp plan CLOUD" on.')
    scene.add_argument('out', metavar='CLOUD', help='output file, .npy or .pcd')
    scene.add_argument('--objects', default='can,bottle,duck', metavar='A,B,...',
                       help='built-in objects (quadgrasp objects), 1 to 5 (default '
                       'can,bottle,duck)')
    scene.add_argument('--seed', type=int, default=0, metavar='N',
                       help='seed of the layout, camera and noise (default 0)')
    scene.set_defaults(func='quadgrasp_ros.cli_cloud:cmd_scene')
    return scene


def add_pad_model_option(parser):
    """Add ``--pad-model`` (the simulated pads, ``Protocol.pad_model``) to a parser."""
    parser.add_argument('--pad-model', choices=('ellipsoid', 'grid'), default='ellipsoid',
                        help='the simulated pads: one soft-finger contact whose torsion is the '
                             "plan's e_n (default), or a grid of sliding-friction points whose "
                             'torsion comes from the simulated point forces')


def add_simulate_parser(subparsers):
    """
    Add the ``simulate`` subcommand to an argparse subparsers object and return its parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.

    """
    parser = subparsers.add_parser(
        'simulate', help='check planned grasps in a MuJoCo simulation',
        description='Execute the grasps of a plan (quadgrasp plan --json) on the mesh in '
                    'MuJoCo: approach, close with the grip force, lift, hold, shake; report '
                    'the success rate and failure reasons per grasp.')
    parser.add_argument('mesh', metavar='MESH', help='mesh file (metres, else --scale)')
    parser.add_argument('--grasps', required=True, metavar='PLAN.json',
                        help='output of quadgrasp plan --json')
    parser.add_argument('--trials', type=int, default=1, metavar='N',
                        help='trials per grasp (default 1; trial 0 without pose noise)')
    parser.add_argument('--friction', type=float, default=None, metavar='MU',
                        help="pad friction coefficient (default: the plan's gripper)")
    parser.add_argument('--force', type=float, default=10.0, metavar='N',
                        help='grip force per finger, newtons (default 10)')
    parser.add_argument('--mass', type=float, default=None, metavar='KG',
                        help='object mass (default: density times volume)')
    parser.add_argument('--density', type=float, default=1000.0, metavar='KG_M3',
                        help='object density (default 1000)')
    parser.add_argument('--seed', type=int, default=0, metavar='S',
                        help='seed of the pose noise (default 0)')
    parser.add_argument('--clearance', type=float, default=None, metavar='M',
                        help='extra opening per side before closing, metres (default 0.005; '
                             'opening + 2 clearance must fit the stroke)')
    add_pad_model_option(parser)
    parser.add_argument('--json', metavar='FILE', help='write the results as JSON (- stdout)')
    parser.add_argument('--png', metavar='FILE',
                        help='write a picture: one tile per grasp at the end of the hold')
    parser.add_argument('--scale', type=float, default=1.0, metavar='S',
                        help='multiply mesh coordinates by S to get metres')
    parser.set_defaults(func='quadgrasp_ros.cli_simulate:cmd_simulate')
    return parser


def add_batch_parser(subparsers):
    """
    Add the ``batch`` subcommand to an argparse subparsers object and return its parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.

    """
    parser = subparsers.add_parser(
        'batch', help='plan many objects with several grippers into a grasp database',
        description='Plan every (object, gripper) pair and store the ranked grasps in an '
                    'SQLite grasp database (docs/batch.md); resumable: stored pairs are '
                    'skipped. INPUT: mesh files, folders (searched recursively), built-in '
                    'object names, or @FILE (a list of inputs, one per line).')
    parser.add_argument('inputs', metavar='INPUT', nargs='*')
    parser.add_argument('--list', dest='lists', action='append', default=[], metavar='FILE',
                        help='a file listing inputs, one per line (same as @FILE)')
    parser.add_argument('--out', required=True, metavar='DB',
                        help='the grasp database (SQLite file; created when missing)')
    parser.add_argument('--gripper', dest='grippers', action='append', default=None,
                        metavar='PRESET|YAML',
                        help='gripper preset or YAML file; repeat for several (default '
                             'robotiq_2f85)')
    parser.add_argument('--workers', type=int, default=None, metavar='N',
                        help='parallel workers (default: all cores; 1: in this process)')
    parser.add_argument('--backend', choices=('pool', 'ray'), default='pool',
                        help='pool: local process pool (default); ray: one Ray task per '
                             'object')
    parser.add_argument('--address', default=None, metavar='ADDR',
                        help='Ray cluster address (default: start a local Ray)')
    parser.add_argument('--runtime-env', default=None, metavar='JSON|FILE',
                        help="Ray runtime environment of the job's workers: a JSON object or "
                             'a .json/.yaml file (docs/batch.md)')
    parser.add_argument('--ship-code', action='store_true',
                        help="send this process's quadgrasp packages to the Ray workers "
                             '(runtime environment py_modules)')
    parser.add_argument('--retry-failed', action='store_true',
                        help='plan again the pairs recorded as failed')
    parser.add_argument('--top', type=int, default=10, metavar='N',
                        help='grasps stored per pair (default 10)')
    parser.add_argument('--scale', type=float, default=1.0, metavar='S',
                        help='multiply coordinates by S to get metres (0.001 for millimetres)')
    add_plan_options(parser, what='(object, gripper)', mass=False)
    parser.add_argument('--export', default=None, metavar='FILE.parquet',
                        help='after the batch, write every grasp of the database as one '
                             'Parquet row (needs pyarrow); without INPUT: export only')
    add_progress_options(parser)
    parser.set_defaults(func='quadgrasp_ros.cli_batch:cmd_batch', mass=None)
    return parser
