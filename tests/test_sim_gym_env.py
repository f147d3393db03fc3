"""Gymnasium envs: check_env on every registered id; null actions step the sim one period each."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from teleskill.sim import SimConfig
from teleskill.sim.gym_env import EnvConfig
from teleskill.sim.gym_ids import ENV_IDS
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


def test_import_teleskill_registers_the_ids_and_make_imports_the_env():
    """``import teleskill`` alone registers every id without importing MuJoCo; ``make`` then builds the env."""
    code = (
        "import sys, gymnasium, teleskill\n"
        "from teleskill.sim.tasks.registry import TASK_NAMES\n"
        "ids = sorted(i for i in gymnasium.registry if i.startswith('teleskill/'))\n"
        "assert ids == sorted(['teleskill/Pouring-v0', 'teleskill/PickPlace-v0', 'teleskill/MultiSkill-v0']), ids\n"
        "assert len(ids) == len(TASK_NAMES)\n"
        "assert 'mujoco' not in sys.modules and 'teleskill.sim.gym_env' not in sys.modules\n"
        "env = gymnasium.make('teleskill/PickPlace-v0')\n"
        "assert 'teleskill.sim.gym_env' in sys.modules and env.unwrapped.workcell.name == 'pick_place'\n"
        "obs, _ = env.reset(seed=0)\n"
        "assert obs['state'].shape == (16,)\n"
        "env.close()\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
