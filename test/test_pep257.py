"""Run ament_pep257 (the ROS 2 docstring conventions) over the whole source tree."""

import pathlib

from ament_pep257.main import main
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
# Build products are not checked; folders starting with '.' or '_' are skipped by ament_pep257.
EXCLUDED = [str(REPO_ROOT / name) for name in ('build', 'install', 'log')]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=[str(REPO_ROOT), '--exclude', *EXCLUDED])
    assert rc == 0, 'Found code style errors / warnings'
