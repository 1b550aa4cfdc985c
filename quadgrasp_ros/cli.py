"""
The ``quadgrasp`` command: decompose meshes, plan grasps offline, and run the ROS demo.

Subcommands::

    quadgrasp segment MESH [--scale S] [--json FILE] [--png FILE]
    quadgrasp plan MESH... [--gripper PRESET|YAML] [--top N] [--scale S] [--min-quality Q]
                           [--timeout T] [--json FILE] [--png FILE]
    quadgrasp batch INPUT... --out DB [--gripper G]... [--workers N] [--backend pool|ray]
    quadgrasp demo [--object NAME] [--gripper PRESET|YAML] [--top N] [--png FILE]
    quadgrasp objects

MESH is a file trimesh reads (STL, OBJ, PLY, GLB, OFF, ...) or the name of a built-in object
(``quadgrasp objects`` lists them). ``segment`` and ``plan`` never import ROS; ``demo`` starts
the real node in-process with rclpy. The JSON formats are documented in the README
(section "The quadgrasp command").

Exit status: 0 success; 1 an error (one line on stderr, no output file written), a
``--timeout`` that ran out included (the line says "timed out" and to raise ``--timeout``); 2
bad command-line usage; 3 ``plan``/``demo`` ran but found no grasp for at least one mesh (the
outputs are written and say why).

``--timeout T`` of ``plan`` bounds the work on each mesh, the reading of the files and the
decomposition included: the first mesh's budget counts from the start of ``main``, each
other's from the end of the one before; ``batch`` gives every object T seconds from the start
of its job. The outputs (JSON, pictures) and ``--simulate`` come after the budget.
"""

import argparse
import gc
import sys
import time

from quadgrasp_ros.cli_batch import add_batch_parser
from quadgrasp_ros.cli_cloud import add_cloud_options, add_scene_parser
from quadgrasp_ros.cli_demo import cmd_demo, DEFAULT_DEMO_OBJECT, DEFAULT_DEMO_PNG
from quadgrasp_ros.cli_io import add_progress_options
from quadgrasp_ros.cli_io import CliError, EXIT_ERROR, EXIT_NO_GRASP, EXIT_OK  # noqa: F401
from quadgrasp_ros.cli_io import EXIT_USAGE, load_mesh, LoadedMesh  # noqa: F401
from quadgrasp_ros.cli_objects import cmd_objects
from quadgrasp_ros.cli_plan import add_plan_options, cmd_plan, cmd_segment
from quadgrasp_ros.cli_simulate import add_simulate_parser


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
    segment.set_defaults(func=cmd_segment)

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
    add_common(plan)
    add_cloud_options(plan)
    plan.set_defaults(func=cmd_plan)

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
    demo.set_defaults(func=cmd_demo)

    add_scene_parser(sub)

    objects = sub.add_parser('objects', help='list the built-in objects and gripper presets')
    objects.set_defaults(func=cmd_objects)
    return parser


def main(argv=None):
    """
    Run the ``quadgrasp`` command with ``argv`` (default ``sys.argv[1:]``); return status.

    The command's clock starts here (``args.started``, ``time.perf_counter()`` seconds): the
    ``--timeout`` budgets count from it. Called without ``argv`` (the installed command, whose
    process ends with it), the heap is frozen on return (``gc.freeze``): the interpreter's
    final collections then skip it, which saved 0.3-1 s at the exit of a ``plan`` process
    (docs/cli_startup.md).
    """
    if argv is None:
        try:
            return _main(argv)
        finally:
            gc.freeze()
    return _main(argv)


def _main(argv):
    """Run the command (``main`` without the exit of the process); return the status."""
    started = time.perf_counter()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code) if isinstance(exit_.code, int) else EXIT_USAGE
    args.started = started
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
