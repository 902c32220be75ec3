from __future__ import annotations

import pytest

from pug_sim.env import Env
from pug_sim.world import Control, load_world

from .test_world import FIGURE1


def _run(seed: int, noise: tuple[float, float]) -> list[object]:
    env = Env(load_world(FIGURE1), dt=0.02, noise=noise, max_time=2.0)
    obs, _ = env.reset(seed=seed)
    out: list[object] = [obs]
    truncated = False
    while not truncated:
        obs, _, _, truncated, _ = env.step(Control(0.02, 0.5))
        out.append(obs)
    env.close()
    return out


def test_same_seed_same_run() -> None:
    assert _run(3, (0.05, 1.0)) == _run(3, (0.05, 1.0))
    assert _run(3, (0.05, 1.0)) != _run(4, (0.05, 1.0))
    assert _run(3, (0.0, 0.0)) == _run(4, (0.0, 0.0))


def test_reward_and_termination() -> None:
    env = Env(load_world(FIGURE1), dt=0.02)
    env.reset(seed=0)
    total, terminated, steps = 0.0, False, 0
    while not terminated and steps < 1000:
        _, reward, terminated, _, info = env.step(Control(0.05, 0.0))
        total += reward
        steps += 1
    assert terminated and info["collisions"] == 1
    assert total == pytest.approx(10.0 - 20.0)
