"""A small generated dataset with the item layout of :class:`teleskill.data.dataset.SkillDataset`.

Each episode moves the TCP from a random start towards a random target (drawn as a red square on a
grey image, whose position encodes the target) and closes the gripper on arrival, so the image and
state determine the next skill: enough structure for the HSN to learn, in memory, in milliseconds.
Used by tests and benchmarks.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from teleskill.spaces import ACTION_DIM, STATE_DIM, null_action, start_action


class SyntheticSkillDataset(Dataset):
    """Items: ``image`` uint8 (3, h, w) RGB, ``state`` float32 (16,), ``actions`` float32 (H, 9),
    ``mask`` float32 (H,), ``weight`` float32 (), ``episode`` int64, ``t`` int64.

    Args:
        episodes: number of episodes.
        steps: steps per episode.
        horizon: H, actions per item (padded with the null action past the episode end).
        image_size: (h, w) of the images [pixels].
        seed: random seed.
        dt: control period [s]; ``dpos`` is the TCP velocity [m/s] (the step of one period / ``dt``), as in
            :mod:`teleskill.spaces`.
    """

    def __init__(
        self,
        episodes: int = 8,
        steps: int = 40,
        horizon: int = 10,
        image_size: tuple[int, int] = (32, 32),
        seed: int = 0,
        dt: float = 1 / 30,
    ) -> None:
        rng = np.random.default_rng(seed)
        h, w = image_size
        self.horizon = horizon
        self.images = np.full((episodes, steps, h, w, 3), 110, dtype=np.uint8)
        self.states = np.zeros((episodes, steps, STATE_DIM), dtype=np.float32)
        self.actions = np.zeros((episodes, steps, ACTION_DIM), dtype=np.float32)
        for e in range(episodes):
            target = rng.uniform([0.25, -0.15], [0.45, 0.15])
            pos = np.array([*rng.uniform([0.25, -0.15], [0.45, 0.15]), 0.15])
            closed = False
            for t in range(steps):
                step = np.zeros(3)
                step[:2] = np.clip(target - pos[:2], -0.004, 0.004)
                closed = closed or bool(np.linalg.norm(target - pos[:2]) < 0.01)
                a = null_action()
                a[0:3] = step / dt
                a[7] = 1.0 if closed else -1.0
                s = np.zeros(STATE_DIM)
                s[0] = np.arctan2(pos[1], pos[0])
                s[6:9] = pos
                s[12] = 1.0
                s[13] = 0.0 if closed else 1.0
                s[14] = 1.0
                self.states[e, t], self.actions[e, t] = s, a
                cy = int((target[0] - 0.25) / 0.2 * (h - 6)) + 3
                cx = int((target[1] + 0.15) / 0.3 * (w - 6)) + 3
                py = int((pos[0] - 0.25) / 0.2 * (h - 4)) + 2
                px = int((pos[1] + 0.15) / 0.3 * (w - 4)) + 2
                img = self.images[e, t]
                img[max(cy - 3, 0) : cy + 3, max(cx - 3, 0) : cx + 3] = (220, 30, 30)
                img[max(py - 2, 0) : py + 2, max(px - 2, 0) : px + 2] = (30, 30, 220)
                pos = pos + step
        self.index = [(e, t) for e in range(episodes) for t in range(steps)]
        #: episode id of every item (lets the trainer split episodes without loading images).
        self.item_episodes = np.array([e for e, _ in self.index], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.index)

    def episode_arrays(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """Per episode: (id, (T, H, W, 3) uint8 images, (T, 16) states, (T, 9) actions)."""
        return [(e, self.images[e], self.states[e], self.actions[e]) for e in range(len(self.images))]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, t = self.index[i]
        n = self.actions.shape[1]
        acts = np.tile(null_action().astype(np.float32), (self.horizon, 1))
        real = min(self.horizon, n - t)
        acts[:real] = self.actions[e, t : t + real]
        mask = np.zeros(self.horizon, dtype=np.float32)
        mask[:real] = 1.0
        return {
            "image": torch.from_numpy(np.ascontiguousarray(self.images[e, t].transpose(2, 0, 1))),
            "state": torch.from_numpy(self.states[e, t].copy()),
            "prev_action": torch.from_numpy((self.actions[e, t - 1] if t > 0 else start_action()).astype(np.float32)),
            "actions": torch.from_numpy(acts),
            "mask": torch.from_numpy(mask),
            "weight": torch.tensor(1.0),
            "episode": torch.tensor(e, dtype=torch.int64),
            "t": torch.tensor(t, dtype=torch.int64),
        }


def untrained_model(cfg):
    """A seeded (``torch.manual_seed(0)``), untrained HSN in eval mode with unit state statistics and a
    5 cm/s ``dpos`` scale: a policy that runs, for tests and benchmarks where success does not matter."""
    from teleskill.skills.hsn import HSN

    torch.manual_seed(0)
    model = HSN(cfg)
    std = np.ones(ACTION_DIM)
    std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(STATE_DIM), np.ones(STATE_DIM), np.zeros(ACTION_DIM), std)
    return model.eval()
