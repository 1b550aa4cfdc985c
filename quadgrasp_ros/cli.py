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

import gc
import importlib
import os
import sys
import time

from quadgrasp_ros.cli_parser import build_parser, CliError, EXIT_ERROR, EXIT_INTERRUPTED
from quadgrasp_ros.cli_parser import EXIT_NO_GRASP, EXIT_OK  # noqa: F401 (the statuses, here)
from quadgrasp_ros.cli_parser import EXIT_USAGE


def main(argv=None):
    """
    Run the ``quadgrasp`` command with ``argv`` (default ``sys.argv[1:]``); return status.

    The command's clock starts here (``args.started``, ``time.perf_counter()`` seconds): the
    ``--timeout`` budgets count from it. Called without ``argv`` (the installed command, whose
    process ends with it), the heap is frozen on return (``gc.freeze``): the interpreter's
    final collections then skip it, which saved 0.3-1 s at the exit of a ``plan`` process
    (docs/cli_startup.md). An interrupted run of the installed command (status
    ``EXIT_INTERRUPTED``) ends its process here (``end_interrupted``).
    """
    if argv is None:
        try:
            status = _main(argv)
        finally:
            gc.freeze()
        if status == EXIT_INTERRUPTED:
            end_interrupted(status)
        return status
    return _main(argv)


def end_interrupted(status):
    """
    End an interrupted process at once, after its output and Ray's disconnect.

    By now the command has closed its database and stopped its workers and written its
    summary. The interpreter's teardown of the native modules after an interrupt aborted the
    process about once in a few hundred runs ("terminate called without an active exception",
    status -6 instead of 130: a native thread pool destroyed while one of its threads still
    ran); it is skipped. A Ray driver is disconnected first, as Ray's own exit handler would.
    """
    ray = sys.modules.get('ray')
    if ray is not None and ray.is_initialized():
        ray.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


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
        module, name = args.func.split(':')
        command = getattr(importlib.import_module(module), name)
        return command(args)
    except CliError as error:
        # One line, whatever the underlying message (YAML errors span several).
        print(f'quadgrasp {args.command}: error: {" ".join(str(error).split())}',
              file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f'quadgrasp {args.command}: interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as error:  # a bug, not bad input: one line unless --debug
        if args.debug:
            raise
        first = (str(error).strip().splitlines() or [''])[0]
        print(f'quadgrasp {args.command}: internal error: {type(error).__name__}: {first} '
              f'(run with --debug for the traceback and report it)', file=sys.stderr)
        return EXIT_ERROR


if __name__ == '__main__':
    sys.exit(main())
