"""Shared pytest fixtures and per-run ROS isolation for the quadgrasp tests."""

import os
import pathlib

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO_ROOT.parent / 'shared' / 'meshes'

# Keep DDS traffic of this test run on this machine and away from other runs: a domain id
# derived from the process id, unless the caller chose one.
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


@pytest.fixture(scope='session')
def repo_root():
    """Return the repository root directory."""
    return REPO_ROOT


@pytest.fixture(scope='session')
def shared_meshes_dir():
    """Return the directory of real meshes beside the clone, or skip when it is absent."""
    env = os.environ.get('QUADGRASP_SHARED_MESHES')
    path = pathlib.Path(env) if env else SHARED_MESHES
    if not (path / 'meshes.json').is_file():
        pytest.skip(f'real meshes not found at {path} (set QUADGRASP_SHARED_MESHES)')
    return path
