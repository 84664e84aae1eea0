"""The Gymnasium env: checkers, reward parts by hand, determinism, validation, observations."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import leaps_mj  # noqa: F401  (registers the env)
from leaps_mj.dsl.ast import Action, Cond, If, Program, While
from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
from leaps_mj.dsl.tokens import Tok
from leaps_mj.sim.arena import load_arena
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.primitives import REWARD_PARTS
from leaps_mj.sim.starts import (
    MIN_OBSTACLE_CLEARANCE,
    NEAR_RING,
    check_start,
    sample_goal,
    sample_start,
)


def _env(**kw) -> ArenaEnv:
    return ArenaEnv(obs_mode=kw.pop("obs_mode", "vector"), **kw)


def test_registered_on_import():
    env = gym.make("leaps_mj/Arena-v0", obs_mode="vector")
    assert isinstance(env.unwrapped, ArenaEnv)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (10,) and obs.dtype == np.float32
    env.close()


@pytest.mark.parametrize("obs_mode", ["grid", "vector"])
def test_gymnasium_check_env(obs_mode):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the env triggers no checker warning
        check_env(_env(obs_mode=obs_mode), skip_render_check=True)


@pytest.mark.parametrize("obs_mode", ["grid", "vector"])
def test_sb3_check_env(obs_mode):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the float32 32x32 grid is not an SB3 "image"
        check_env(_env(obs_mode=obs_mode), warn=True)


def _start(env, start, goal):
    env.reset(seed=0, options={"start": start, "goal": goal})


def test_reward_parts_of_a_straight_run_to_the_goal():
    env = _env()
    _start(env, (0.7, 0.7, math.pi / 4), (1.0, 1.0))
    for i in range(3):
        _, reward, terminated, truncated, info = env.step(np.array([0.1, 0.0], np.float32))
        assert info["reward/potential"] == pytest.approx(1.0, abs=1e-2)  # 10 x 0.1 closer
        assert info["reward/goal"] == (50.0 if i == 2 else 0.0)
        assert info["reward/crash"] == info["reward/bounce"] == info["reward/idle"] == 0.0
        assert reward == pytest.approx(sum(info[k] for k in REWARD_PARTS))
        assert terminated == (i == 2) and not truncated
    assert info["success"] and env.episode_return == pytest.approx(53.0, abs=1e-2)
    assert env.pose[0] == pytest.approx(0.7 + 0.3 / math.sqrt(2), abs=1e-6)


def test_reward_parts_of_a_crash():
    env = _env()
    _start(env, (0.305, 0.5, 0.0), (0.0, 1.0))
    _, reward, terminated, _, info = env.step([0.35, 0.0])
    # Substeps of 0.01 end at x = 0.315, ..., 0.375, 0.385: the first that ends past the touching
    # point 0.38 (disc on the face x = 0.4) is where the contact stops it.
    assert env.pose[0] == pytest.approx(0.385, abs=1e-9)
    potential = 10 * (math.hypot(0.305, 0.5) - math.hypot(0.385, 0.5))
    assert info["crashed"] and terminated and not info["success"]
    assert info["reward/crash"] == -20.0
    assert info["reward/potential"] == pytest.approx(potential, abs=1e-2)
    assert reward == pytest.approx(-20.0 + potential, abs=1e-2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0.1, 0.0])


def test_reward_parts_of_a_wall_bounce_and_an_idle_turn():
    env = _env()
    _start(env, (0.105, 0.5, math.pi), (1.0, 1.0))
    _, reward, terminated, _, info = env.step([0.2, 0.0])
    # As for a crash: the wall stops the centre at the first substep end past x = 0.02.
    assert env.pose[0] == pytest.approx(0.015, abs=1e-9)
    potential = 10 * (math.hypot(0.895, 0.5) - math.hypot(0.985, 0.5))
    assert info["bounced"] and not terminated
    assert info["reward/bounce"] == -2.0 and info["reward/idle"] == 0.0
    assert info["reward/potential"] == pytest.approx(potential, abs=1e-2)
    assert reward == pytest.approx(-2.0 + potential, abs=1e-2)
    _, reward, _, _, info = env.step([0.0, 0.5])  # a TURN at the wall: idle, not a bounce
    assert info["reward/idle"] == -0.1 and info["reward/bounce"] == 0.0
    assert reward == pytest.approx(-0.1, abs=1e-6)


def test_truncated_after_max_steps_and_program_end_is_not_terminal():
    env = _env()
    _start(env, (0.2, 0.5, 0.0), (1.0, 1.0))
    for i in range(50):
        _, _, terminated, truncated, _ = env.step([0.0, 0.3])
        assert not terminated and truncated == (i == 49)
    assert env.steps == 50 and env.done


def test_same_seed_same_episode_bit_identical():
    def episode(seed):
        env = _env(obs_mode="grid")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        trace = [obs]
        for _ in range(50):
            obs, r, term, trunc, info = env.step(rng.uniform([0, -1], [0.35, 1]))
            trace += [obs, r, info["pose"]]
            if term or trunc:
                break
        return trace

    a, b = episode(7), episode(7)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(episode(8)[0], a[0])


class _Spy:
    """A World that forwards to the env and keeps each primitive and its outcome."""

    def __init__(self, env: ArenaEnv):
        self.env, self.calls = env, []

    def measure(self, kind: Tok) -> float:
        return self.env.measure(kind)

    def primitive(self, move: float, turn: float) -> bool:
        done = self.env.primitive(move, turn)
        self.calls.append(((move, turn), self.env.last_outcome))
        return done


def test_program_runs_on_the_env_through_the_same_path_as_step():
    program = Program(
        (
            Action(Tok.MOVE, 0.2),
            While(
                Cond(Tok.NEAR_GOAL, 0.2, nots=1),
                (
                    If(Cond(Tok.FACING_GOAL, 0.4, nots=1), (Action(Tok.TURN, 0.5),)),
                    If(Cond(Tok.NEAR_OBSTACLE, 0.1), (Action(Tok.TURN, 1.0),)),
                    Action(Tok.MOVE, 0.25),
                ),
            ),
        )
    )
    env = _env()
    for seed in range(5):
        env.reset(seed=seed)
        spy = _Spy(env)
        result = run_program(program, spy, InterpreterConfig(mode="cyclic"))
        assert result.steps == len(spy.calls) == env.steps
        # Replaying the same primitives through env.step gives the same rewards and poses.
        env.reset(seed=seed)
        for (move, turn), out in spy.calls:
            _, reward, *_, info = env.step([move, turn])
            assert reward == out.reward and info["pose"] == out.pose
    assert env.last_outcome.substeps is None


def test_measure_matches_the_geometry():
    env = _env()
    _start(env, (0.2, 0.3, math.pi / 2), (1.0, 1.0))
    assert env.measure(Tok.NEAR_GOAL) == pytest.approx(math.hypot(0.8, 0.7))
    assert env.measure(Tok.FACING_GOAL) == pytest.approx(math.pi / 2 - math.atan2(0.7, 0.8))
    assert env.measure(Tok.NEAR_OBSTACLE) == pytest.approx(math.hypot(0.2, 0.1))
    assert env.measure(Tok.NEAR_BORDER) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="condition"):
        env.measure(Tok.MOVE)


def test_invalid_actions_starts_and_goals_raise():
    env = _env()
    env.reset(seed=0)
    for bad in ([np.nan, 0.0], [0.1, np.inf]):
        with pytest.raises(ValueError, match="finite"):
            env.step(bad)
    with pytest.raises(ValueError, match="finite"):
        env.primitive(float("nan"), 0.0)
    with pytest.raises(ValueError, match="move_dist"):
        env.step([0.1, 0.2, 0.3])
    cases = [
        ((0.5, 0.5, 0.0), "inside the obstacle"),
        ((0.39, 0.5, 0.0), "inside the obstacle"),
        ((0.01, 0.5, 0.0), "inside a wall"),
        ((1.2, 0.5, 0.0), "outside the arena"),
        ((0.95, 0.95, 0.0), "goal region"),
        ((0.2, 0.2), r"\[x, y, theta\]"),
        ((0.2, np.nan, 0.0), "finite"),
    ]
    for start, message in cases:
        with pytest.raises(ValueError, match=message) as err:
            env.reset(options={"start": start, "goal": (1.0, 1.0)})
        assert str(start[0]) in str(err.value) or "nan" in str(err.value)
    with pytest.raises(ValueError, match="outside the arena"):
        env.reset(options={"goal": (1.5, 0.5)})
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"goal": (np.inf, 0.5)})


def test_reset_options_and_fixed_goal():
    env = _env()
    _, info = env.reset(seed=3, options={"goal": (0.3, 0.8)})  # any point in the arena
    assert env.goal == info["goal"] == (0.3, 0.8)
    assert not load_arena().layout.in_goal(*env.pose[:2], env.goal)
    env = _env(goal=(0.0, 1.0))
    assert {env.reset(seed=s)[1]["goal"] for s in range(10)} == {(0.0, 1.0)}
    # A given start with a random goal: never the corner whose region holds the start.
    env = _env()
    goals = {env.reset(seed=s, options={"start": (0.05, 0.05, 0.0)})[1]["goal"] for s in range(40)}
    assert goals == {(0.0, 1.0), (1.0, 0.0), (1.0, 1.0)}
    assert env.pose == (0.05, 0.05, 0.0)


def test_goals_are_uniform_over_the_corners():
    env = _env()
    counts: dict = {}
    for s in range(400):
        g = env.reset(seed=s)[1]["goal"]
        counts[g] = counts.get(g, 0) + 1
    assert len(counts) == 4 and min(counts.values()) > 70


def test_start_sampler_follows_the_spec_and_is_reproducible():
    lay = load_arena().layout
    rng = np.random.default_rng(0)
    in_ring = []
    for prob in (1.0, 0.0, 0.3):
        n_ring = 0
        for _ in range(1500):
            goal = sample_goal(rng, lay)
            x, y, th = sample_start(rng, goal, lay, near_obstacle_prob=prob)
            d = lay.obstacle_distance(x, y)
            assert d >= MIN_OBSTACLE_CLEARANCE and not lay.in_goal(x, y, goal)
            assert lay.border_distance(x, y) >= lay.agent_radius and -math.pi <= th <= math.pi
            check_start((x, y, th), goal, lay)
            n_ring += NEAR_RING[0] <= d <= NEAR_RING[1]
        in_ring.append(n_ring / 1500)
    assert in_ring[0] == 1.0
    # 30% drawn in the ring, plus the uniform draws that happen to land there.
    assert in_ring[2] == pytest.approx(0.3 + 0.7 * in_ring[1], abs=0.04)
    # Common random numbers: the same generator state gives the same starts.
    a = [sample_start(np.random.default_rng(5), (1.0, 1.0), lay) for _ in range(3)]
    b = [sample_start(np.random.default_rng(5), (1.0, 1.0), lay) for _ in range(3)]
    assert a == b


def test_grid_observation_layout():
    env = _env(obs_mode="grid")
    obs, _ = env.reset(options={"start": (0.25, 0.8, math.pi / 2), "goal": (1.0, 1.0)})
    assert obs.shape == (16, 32, 32) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    np.testing.assert_allclose(obs[0], 0.25)
    np.testing.assert_allclose(obs[1], 0.8)
    np.testing.assert_allclose(obs[2], 0.0, atol=1e-7)
    np.testing.assert_allclose(obs[3], 1.0)
    # Goal (1, 1) is the top-right corner: rows 0-2 (y near 1), columns 29-31 (x near 1).
    goal_cells = np.zeros((32, 32), np.float32)
    goal_cells[:3, 29:] = 1.0
    np.testing.assert_array_equal(obs[4], goal_cells)
    obstacle_cells = np.zeros((32, 32), np.float32)
    obstacle_cells[13:19, 13:19] = 1.0
    np.testing.assert_array_equal(obs[5], obstacle_cells)
    d_goal = math.hypot(0.75, 0.2)
    np.testing.assert_allclose(obs[6], d_goal / math.sqrt(2), rtol=1e-6)
    facing = math.pi / 2 - math.atan2(0.2, 0.75)
    np.testing.assert_allclose(obs[7], (1 + math.cos(facing)) / 2, rtol=1e-6)
    np.testing.assert_allclose(obs[8], math.hypot(0.15, 0.2) / 0.6, rtol=1e-6)
    np.testing.assert_allclose(obs[9], 0.2 / 0.5, rtol=1e-6)
    assert not obs[10:].any()
    vec, _ = _env().reset(options={"start": env.pose, "goal": env.goal})
    np.testing.assert_allclose(vec, [*obs[:4, 0, 0], 1.0, 1.0, *obs[6:10, 0, 0]], rtol=1e-6)


def test_render_gives_the_top_camera_frame():
    env = _env(render_mode="rgb_array", render_size=64)
    env.reset(options={"start": (0.1, 0.9, 0.0), "goal": (1.0, 0.0)})
    frame = env.render()
    env.close()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    # The view spans [-0.05, 1.05]; the blue agent at (0.1, 0.9) is near row 9, column 9.
    r, g, b = frame[8:11, 8:11].reshape(-1, 3).mean(axis=0)
    assert b > r + 40
    assert _env().render() is None  # no render_mode
