"""The dm_control face of the arena: dm_env's own conformance tests, and agreement with the
Gymnasium env on a fixed action sequence."""

from __future__ import annotations

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import StepType, test_utils

from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.suite import load


class ArenaDmEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's EnvironmentTestMixin: specs, reset/step types, long random episodes."""

    def make_object_under_test(self):
        return load(seed=0)


ACTIONS = [(0.2, 0.5), (0.35, -1.0), (0.0, 0.3), (0.3, 0.0), (0.1, 1.0), (0.35, 0.2)] * 4


@pytest.mark.parametrize(
    "start, goal",
    [((0.2, 0.2, 0.0), (1.0, 1.0)), ((0.8, 0.3, 2.0), (0.0, 1.0)), ((0.3, 0.5, 0.0), (1.0, 0.0))],
)
def test_both_faces_give_the_same_poses_and_returns(start, goal):
    gym_env = ArenaEnv(obs_mode="vector")
    obs, _ = gym_env.reset(options={"start": start, "goal": goal})
    dm = load(start=start, goal=goal)
    ts = dm.reset()
    np.testing.assert_allclose(ts.observation["features"], obs, atol=1e-6)
    for action in ACTIONS:
        obs, reward, terminated, truncated, info = gym_env.step(np.array(action))
        ts = dm.step(action)
        np.testing.assert_allclose(dm.physics.pose(), info["pose"], atol=1e-9)
        assert ts.reward == pytest.approx(reward, abs=1e-9)
        np.testing.assert_allclose(ts.observation["features"], obs, atol=1e-6)
        if terminated or truncated:
            assert ts.step_type == StepType.LAST
            assert ts.discount == (0.0 if terminated else 1.0)
            break
        assert ts.step_type == StepType.MID


def test_a_seed_fixes_the_episodes():
    a, b = load(seed=3), load(seed=3)
    for _ in range(3):
        ta, tb = a.reset(), b.reset()
        np.testing.assert_array_equal(ta.observation["features"], tb.observation["features"])
    starts = {tuple(load(seed=s).reset().observation["features"].tolist()) for s in range(5)}
    assert len(starts) == 5  # and the seed is what chooses them


def test_time_limit_is_a_last_step_with_discount_one():
    dm = load(seed=1, start=(0.15, 0.5, 3.14159), goal=(1.0, 1.0))
    dm.reset()
    steps = 0
    while True:
        ts = dm.step((0.0, 0.1))  # turning in place: never reaches the goal, never crashes
        steps += 1
        if ts.last():
            break
    assert steps == 50 and ts.discount == 1.0
