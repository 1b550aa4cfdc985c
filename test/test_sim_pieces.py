"""The simulator's CoACD concavity threshold is bounded in absolute terms (simulation.convex)."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.simulation import CoacdParams
from quadgrasp_core.simulation import convex


def _box(size):
    """Return the 8 corner vertices (8, 3) float64 m of an axis-aligned box ``size``."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    return (corners - 0.5) * np.asarray(size, dtype=np.float64)


@pytest.mark.parametrize('size', [(0.03, 0.04, 0.0), (0.06, 0.08, 0.12), (0.2, 0.3, 0.4)])
def test_the_threshold_is_the_smaller_of_the_relative_and_the_absolute_bound(size):
    params = CoacdParams()
    diagonal = math.sqrt(sum(s * s for s in size))
    expected = min(params.threshold, params.max_concavity / diagonal)
    assert convex.effective_threshold(_box(size), params) == pytest.approx(expected, rel=1e-12)
    # 5 mm of a 50 mm diagonal is 0.1 > 0.08: small objects keep the relative threshold.
    if diagonal < params.max_concavity / params.threshold:
        assert convex.effective_threshold(_box(size), params) == params.threshold
    else:
        concavity = convex.effective_threshold(_box(size), params) * diagonal
        assert concavity == pytest.approx(params.max_concavity, rel=1e-12)


def test_the_bound_is_part_of_the_cache_key():
    vertices = _box((0.06, 0.08, 0.12))
    faces = np.array([[0, 1, 2]], dtype=np.int64)
    assert (convex.cache_key(vertices, faces, CoacdParams())
            != convex.cache_key(vertices, faces, CoacdParams(max_concavity=0.004)))


@pytest.mark.parametrize('bad', [0.0, -0.001, math.inf, math.nan, '5 mm'])
def test_a_bad_bound_is_refused(bad):
    with pytest.raises(ParameterError, match='max_concavity'):
        CoacdParams(max_concavity=bad)
