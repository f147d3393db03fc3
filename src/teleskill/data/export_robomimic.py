"""Export a repository to one robomimic-style HDF5 file.

Layout::

    data                 attrs total (samples), env_args (JSON)
    data/demo_<k>        attrs num_samples, episode_id, task, source, round, success
        actions (T, 9)   rewards (T,) 1 on the last step of a successful episode   dones (T,)
        states (T, 16)   the teleskill state (not a simulator state)
        obs/<camera>_image (T, H, W, 3) uint8 RGB, obs/joint_pos (T, 6), obs/eef_pos (T, 3),
        obs/eef_quat (T, 4) xyzw, obs/gripper (T, 1), obs/mode (T, 2)
    mask/train, mask/valid   demo names (when val_fraction > 0)
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from teleskill.data.checksum import fsync_path
from teleskill.data.repository import Repository
from teleskill.data.split import split_episodes
from teleskill.errors import DataError
from teleskill.spaces import STATE_SLICES

_OBS = {"joint_pos": "q", "eef_pos": "tcp_pos", "eef_quat": "tcp_quat", "gripper": "gripper", "mode": "mode"}


def export_robomimic(
    repo: Repository, out: str | Path, task: str | None = None, success_only: bool = False,
    val_fraction: float = 0.0, seed: int = 0,
) -> Path:
    """Write the matching episodes to the HDF5 file ``out`` (atomically). Returns its path."""
    import h5py

    out = Path(out)
    if out.suffix not in (".h5", ".hdf5"):
        out = out / "robomimic.hdf5"
    rows = repo.episodes(task=task, success=True if success_only else None)
    if not rows:
        raise DataError(f"no episodes to export from {repo.root} (task={task}, success_only={success_only})")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".partial")
    total = 0
    names: dict[int, str] = {}
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        for k, row in enumerate(rows):
            ep = repo.load(row.id)
            g = data.create_group(f"demo_{k}")
            names[row.id] = f"demo_{k}"
            n = len(ep)
            rewards = np.zeros(n)
            if row.success:
                rewards[-1] = 1.0
            g.create_dataset("actions", data=ep.action)
            g.create_dataset("rewards", data=rewards)
            g.create_dataset("dones", data=ep.done.astype(np.int64))
            g.create_dataset("states", data=ep.state)
            obs = g.create_group("obs")
            for cam, frames in ep.images.items():
                obs.create_dataset(f"{cam}_image", data=frames, chunks=(1, *frames.shape[1:]), compression="gzip",
                                   compression_opts=1)
            for key, sl in _OBS.items():
                obs.create_dataset(key, data=ep.state[:, STATE_SLICES[sl]])
            g.attrs.update({"num_samples": n, "episode_id": row.id, "task": row.task, "source": row.source,
                            "round": row.round, "success": -1 if row.success is None else int(row.success)})
            total += n
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps({
            "env_name": task or "+".join(sorted({r.task for r in rows})), "type": "teleskill",
            "env_kwargs": {"control_hz": rows[0].control_hz, "cameras": rows[0].cameras},
        })
        if val_fraction > 0:
            train, val = split_episodes([r.id for r in rows], val_fraction, seed)
            mask = f.create_group("mask")
            mask.create_dataset("train", data=np.array([names[i] for i in train], dtype="S"))
            mask.create_dataset("valid", data=np.array([names[i] for i in val], dtype="S"))
    fsync_path(tmp)
    os.replace(tmp, out)
    return out
