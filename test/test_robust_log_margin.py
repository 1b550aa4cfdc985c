"""The robust_log_margin metric against a per-sample brute force and closed forms."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.metrics import METRICS
from quadgrasp_core.grasping.metrics import ROBUST_LOG_MARGIN_SATURATION
from quadgrasp_core.grasping.metrics import robust_log_margin_values
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes


def _brute_force(forces, grip_force, margin_force, saturation):
    """Return the metric of one grasp, one sample at a time (the docs' definition)."""
    total = 0.0
    for force in forces:
        if not force <= grip_force:  # inf, NaN-free here, or more than the checked force
            continue
        margin = margin_force / force
        total += min(max(math.log(margin), 0.0) / math.log(saturation), 1.0)
    return total / len(forces)


def test_against_a_per_sample_brute_force():
    rng = np.random.default_rng(7)
    forces = rng.uniform(0.05, 25.0, size=(40, 16))
    forces[rng.random(forces.shape) < 0.15] = math.inf
    for grip_force, margin_force in ((10.0, 10.0), (157.0, 20.0)):
        values = robust_log_margin_values(forces, grip_force, margin_force)
        expected = [_brute_force(row, grip_force, margin_force, ROBUST_LOG_MARGIN_SATURATION)
                    for row in forces]
        np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-15)


def test_closed_forms():
    saturation = ROBUST_LOG_MARGIN_SATURATION
    # Every sample holds saturation ** a times its weight: the value is a.
    for a in (0.0, 0.25, 0.5, 0.9, 1.0):
        forces = np.full((1, 16), 10.0 / saturation ** a)
        assert robust_log_margin_values(forces, 10.0)[0] == pytest.approx(a, abs=1e-12)
    # Beyond the saturation a sample adds 1 / s; a failing one 0: k of s samples -> k / s.
    forces = np.array([[0.01] * 5 + [math.inf] * 11])
    assert robust_log_margin_values(forces, 10.0)[0] == pytest.approx(5.0 / 16.0)
    # Another saturation: margin 4 of saturation 16 is half way on the log scale.
    assert robust_log_margin_values([[2.5]], 10.0, saturation=16.0)[0] == pytest.approx(0.5)


def test_it_keeps_ranking_where_the_surviving_fraction_saturates():
    # Two grasps whose 16 samples all hold (robust 1.0 for both): the one holding more of its
    # weight in every sample scores higher, and a sample needing more force never raises it.
    rng = np.random.default_rng(3)
    safer = rng.uniform(1.0, 3.0, size=16)
    values = robust_log_margin_values(np.vstack([safer, 1.5 * safer]), 10.0)
    assert values[0] > values[1] > 0.0
    for i in range(16):
        harder = safer.copy()
        harder[i] *= 1.2
        assert robust_log_margin_values(harder[None], 10.0)[0] < values[0]


def test_a_sample_above_the_checked_force_fails_whatever_its_margin_against_the_nominal():
    # Auto mode: samples hold at 157 N, margins against the nominal 20 N. A sample needing
    # 30 N holds (margin 2/3 against 20 N: adds 0); one needing 200 N fails (adds 0 too);
    # one needing 2 N adds log(10) / log(S).
    values = robust_log_margin_values([[30.0, 200.0, 2.0, 2.0]], 157.0, margin_force=20.0)
    assert values[0] == pytest.approx(0.5 * math.log(10.0) / math.log(
        ROBUST_LOG_MARGIN_SATURATION))


def test_bad_saturation_is_refused():
    with pytest.raises(ParameterError, match='saturation'):
        robust_log_margin_values([[1.0]], 10.0, saturation=1.0)


def test_a_plan_ranked_by_it_keeps_the_brute_force_value_of_its_samples():
    hand = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=0.5,
                                                       grip_force=10.0)
    graspable = GraspableObject.from_mesh(*shapes.builtin_object('can'))
    plan = plan_grasps(graspable, hand, PlanParams(metric='robust_log_margin', max_grasps=5))
    assert plan.grasps and 'robust_log_margin' in METRICS.names()
    for grasp in plan.grasps:
        assert grasp.ranking_metric == 'robust_log_margin'
        assert grasp.sample_grip_forces is not None
        expected = _brute_force(grasp.sample_grip_forces, 10.0, 10.0,
                                ROBUST_LOG_MARGIN_SATURATION)
        assert grasp.metrics['robust_log_margin'] == pytest.approx(expected, rel=1e-12)
    # Ranked by it: non-increasing down to the ranking's tie quantum (1e-9 of the best).
    values = np.array([g.metrics['robust_log_margin'] for g in plan.grasps])
    assert np.all(np.diff(values) <= 1e-9 * values.max())
