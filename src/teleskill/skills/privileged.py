"""The privileged observation: true object positions in place of the camera image (diagnosis only).

The learning ladder (``teleskill diagnose ladder``) asks whether the rest of the policy (state -> skill ->
actions) can do the task when perception is perfect. For that the skill prior sees, instead of an image
feature, the positions of the task's manipulated object and of its target (``task_info()["object"]`` and
``["target"]``: apple/orange and basket, bottle and cup) **at the start of the episode**, as the seeded
scene placed them, in the robot base frame [m]: a 6-vector ``[object xyz, target xyz]``.

Start positions, not current ones: the recorded episodes do not hold object poses, and a seeded reset of the
simulator reproduces the start scene exactly (checked against the recorded first frame). The robot state
tells the prior where the arm is and whether the gripper is closed, so for *static* scenes the start
positions carry everything the camera would. In a dynamic scene they go stale: this observation is for
static trials and never the default.

The encoder sees the vector twice, as it is and relative to the TCP (``[object - tcp, target - tcp]``, from the
robot state), so the prior need not learn a subtraction to know where to move.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

#: length of the privileged observation vector: object xyz + target xyz [m], base frame.
PRIVILEGED_DIM = 6
#: columns of the 16-d state holding the TCP position [m] (:mod:`teleskill.spaces`).
_TCP = slice(6, 9)


def object_target_positions(workcell: Any) -> np.ndarray:
    """``[object xyz, target xyz]`` [m] (6,), base frame, of the workcell's current task, now.

    Args:
        workcell: a simulated workcell (``object_poses()``, ``task_info()``).
    """
    info = workcell.task_info()
    poses = workcell.object_poses()
    obj, target = str(info["object"]), str(info["target"])
    return np.concatenate([np.asarray(poses[obj][0], float), np.asarray(poses[target][0], float)])


def privileged_features(priv: Tensor, state: Tensor) -> Tensor:
    """``[object xyz, target xyz, object - tcp, target - tcp]`` (B, 12) [m] from the privileged vector (B, 6)
    and the raw 16-d robot state (B, 16)."""
    tcp = state[:, _TCP].to(priv)
    return torch.cat([priv, priv[:, :3] - tcp, priv[:, 3:6] - tcp], dim=-1)


class PrivilegedEncoder(nn.Module):
    """Privileged features (B, 12) (:func:`privileged_features`) -> feature (B, ``out_dim``): standardise,
    then Linear + LeakyReLU twice.

    The standardisation (``mean``/``std`` buffers, saved with the weights) is set from the training data by
    :meth:`set_stats`; until then it is the identity.
    """

    def __init__(self, out_dim: int, in_dim: int = 2 * PRIVILEGED_DIM, hidden: int = 128) -> None:
        super().__init__()
        self.out_dim = int(out_dim)
        self.register_buffer("mean", torch.zeros(in_dim))
        self.register_buffer("std", torch.ones(in_dim))
        self.net = nn.Sequential(
            nn.Linear(in_dim, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, self.out_dim), nn.LeakyReLU(0.2)
        )

    def set_stats(self, mean: Tensor, std: Tensor) -> None:
        """Standardisation statistics (in_dim,) each; a std below 1 mm is taken as 1 mm."""
        self.mean.copy_(mean.to(self.mean))
        self.std.copy_(std.to(self.std).clamp_min(1e-3))

    def forward(self, features: Tensor) -> Tensor:
        return self.net((features.float() - self.mean) / self.std)


#: largest fraction of pixels of a recorded first frame that may differ by more than 24 levels (of 255) from
#: the re-built start scene (an identical scene renders identically: 0; a fruit moved by a few cm: 3-6 %).
START_FRAME_TOLERANCE = 0.01


def start_positions(repo: Any, episode_ids: list[int], sim: Any = None, check: bool = True) -> dict[int, np.ndarray]:
    """The privileged observation of each episode: its seeded start scene's ``[object xyz, target xyz]`` [m].

    Each episode's workcell is reset with the episode's seed under the simulator settings it was recorded
    with: those stored in the episode (``metadata["sim"]``, written by ``teleskill collect``), else ``sim``. With ``check`` the re-built scene is rendered from one recorded camera and compared with
    the episode's first frame, so a wrong ``sim`` is an error, never silently wrong positions.

    Args:
        repo: a :class:`teleskill.data.repository.Repository`.
        episode_ids: catalog ids (scripted or seeded episodes of simulated tasks).
        sim: the :class:`teleskill.sim.config.SimConfig` of episodes that do not store theirs (None: the
            defaults), e.g. the demo's narrowed pick-and-place region.
        check: compare the first frame (see :data:`START_FRAME_TOLERANCE`).

    Raises:
        DataError: an episode without a seed, or whose start scene does not match its recording.
    """
    import json

    from teleskill.config import from_dict
    from teleskill.errors import DataError
    from teleskill.sim import make_workcell
    from teleskill.sim.config import SimConfig

    cells: dict[str, Any] = {}
    out: dict[int, np.ndarray] = {}
    try:
        for eid in episode_ids:
            ep = repo.load(eid, cameras=None if check else [])
            task, seed = ep.info.task, ep.info.seed
            if seed is None:
                raise DataError(f"episode {eid} has no seed: the privileged observation needs seeded sim episodes")
            recorded = ep.info.metadata.get("sim")  # stored by `teleskill collect` since schema 2
            cfg = from_dict(SimConfig, recorded, "sim") if recorded is not None else sim
            key = f"{task}:{json.dumps(recorded, sort_keys=True)}"
            if key not in cells:
                cells[key] = make_workcell(task, config=cfg, seed=int(seed))
            wc = cells[key]
            wc.reset(int(seed))
            out[eid] = object_target_positions(wc)
            if check and ep.images:
                cam, frames = next(iter(sorted(ep.images.items())))
                h, w = frames.shape[1:3]
                diff = np.abs(wc.render(cam, h, w).astype(float) - frames[0].astype(float))
                off = float((diff > 24).mean())
                if off > START_FRAME_TOLERANCE:
                    raise DataError(
                        f"episode {eid} (seed {seed}): the re-built start scene differs from its first {cam!r} frame "
                        f"({off:.1%} of the pixels); pass the simulator settings it was recorded with "
                        "(train's --set sim.KEY=VALUE)"
                    )
    finally:
        for wc in cells.values():
            wc.close()
    return out
