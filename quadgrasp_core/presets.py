"""
Where gripper preset files are found and what they are called (no numpy, no YAML parsing).

``gripper_dirs`` gives the search path of the preset YAML files; ``available_grippers`` their
names. ``gripper.load_gripper`` reads them; ``quadgrasp objects`` lists the names without
importing the planner (docs/cli_startup.md).
"""

import os
import pathlib

__all__ = ['available_grippers', 'GRIPPER_PATH_ENV', 'gripper_dirs']

#: Environment variable with extra preset directories (``os.pathsep`` separated), searched first.
GRIPPER_PATH_ENV = 'QUADGRASP_GRIPPER_PATH'


def gripper_dirs():
    """
    Return the directories searched for preset YAML files, in search order.

    1. The directories of the environment variable ``QUADGRASP_GRIPPER_PATH``.
    2. ``config/grippers`` of the source tree (beside this package).
    3. ``share/quadgrasp_ros/config/grippers`` of the install prefix this package runs from
       (``<prefix>/lib/pythonX.Y/site-packages/quadgrasp_core``), which is where setup.py
       installs the presets; found without importing ROS.
    """
    dirs = []
    env = os.environ.get(GRIPPER_PATH_ENV, '')
    dirs.extend(pathlib.Path(part) for part in env.split(os.pathsep) if part)
    here = pathlib.Path(__file__).resolve().parent
    dirs.append(here.parent / 'config' / 'grippers')
    if len(here.parents) > 3:
        dirs.append(here.parents[3] / 'share' / 'quadgrasp_ros' / 'config' / 'grippers')
    return dirs


def available_grippers(dirs=None):
    """Return the sorted names of the preset files in ``dirs`` (default ``gripper_dirs()``)."""
    names = set()
    for directory in (gripper_dirs() if dirs is None else dirs):
        directory = pathlib.Path(directory)
        if directory.is_dir():
            names.update(path.stem for path in directory.glob('*.yaml'))
    return sorted(names)
