"""Gymnasium envs: check_env on every registered id; null actions step the sim one period each."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from teleskill.sim import SimConfig
from teleskill.sim.gym_env import ENV_IDS, EnvConfig
from teleskill.spaces import null_action


def _config():
    sim = SimConfig()
    sim.pouring.n_beads = 12
    sim.pouring.settle_s = 0.05
    return EnvConfig(image_size=32, max_steps=50, sim=sim)


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_check_env(env_id):
    env = gym.make(env_id, config=_config())
    try:
        check_env(env.unwrapped, skip_render_check=True)
        obs, info = env.reset(seed=0)
        assert obs["image"].shape == (32, 32, 3) and obs["image"].dtype == np.uint8
        assert obs["state"].shape == (16,) and np.all(np.isfinite(obs["state"]))
        t0 = env.unwrapped.workcell.time
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(null_action().astype(np.float32))
        assert env.unwrapped.workcell.time == pytest.approx(t0 + 5 / 30, abs=1e-6)
        assert np.all(np.isfinite(obs["state"])) and not info["estopped"]
        assert reward == 0.0 and not terminated and "success" in info
    finally:
        env.close()
