"""Run ament_flake8 (the ROS 2 flake8 configuration) over the whole source tree."""

import pathlib

from ament_flake8.main import main_with_errors
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
# Directory names never checked: environments, build products and caches.
EXCLUDED_DIRS = ['.venv', '.git', 'build', 'install', 'log', '__pycache__', '.pytest_cache']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch):
    # ament_flake8 also walks the working directory for folders to skip: make it the repository.
    monkeypatch.chdir(REPO_ROOT)
    rc, errors = main_with_errors(argv=[str(REPO_ROOT), '--exclude', *EXCLUDED_DIRS])
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
