"""Import episodes recorded by the paper authors' code (one HDF5 file per episode).

Their layout (``dataset/<task>/batchN/rollout_k.h5``)::

    traj0/images    (T, 480, 640, 3) uint8   camera frames (their RealSense stream is BGR)
    traj0/states    (T, 16)                  same state layout as teleskill.spaces
    traj0/actions   (T, 9)                   same action layout
    traj0/pad_mask  (T,)                     1 for real steps, 0 for padding
    traj0/info, traj0/extra                  groups of extra values (kept as metadata when scalar)

They carry no timestamps: steps are given timestamps at ``fps`` and the episode's metadata says
``timestamps_synthesised: true`` (the achieved rate of an import is therefore not a measurement).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.data.checksum import sha256_file
from teleskill.data.repository import Repository
from teleskill.data.schema import Step
from teleskill.errors import DataError

log = logging.getLogger(__name__)


@dataclass
class ImportReport:
    """Episode ids created, files skipped because already imported, and (path, reason) failures."""

    imported: list[int] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)


def _task_from_path(path: Path) -> str:
    parent = path.parent
    if parent.name.startswith("batch"):
        parent = parent.parent
    return parent.name


def _scalars(group: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in group.items() if group is not None else []:
        if hasattr(v, "shape") and v.shape in ((), (1,)):
            val = v[()]
            out[k] = val.item() if hasattr(val, "item") else (val.decode() if isinstance(val, bytes) else val)
    for k, v in (group.attrs.items() if group is not None else []):
        out[k] = v.item() if hasattr(v, "item") else (v.decode() if isinstance(v, bytes) else v)
    return out


def read_aai4r(path: Path, channel_order: str = "bgr") -> dict[str, Any]:
    """Arrays of one aai4r file with padding removed and images RGB; DataError naming the file."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            g = f["traj0"]
            images = g["images"][()]
            states = g["states"][()]
            actions = g["actions"][()]
            pad = g["pad_mask"][()] if "pad_mask" in g else np.ones(len(states))
            extra = {"info": _scalars(g.get("info")), "extra": _scalars(g.get("extra"))}
    except (OSError, KeyError) as e:
        raise DataError(f"{path}: not a readable aai4r episode (expected traj0/images, states, actions): {e}") from e
    real = np.asarray(pad).reshape(-1) > 0.5
    if not (len(images) == len(states) == len(actions) == len(real)):
        raise DataError(f"{path}: traj0 datasets have different lengths "
                        f"(images {len(images)}, states {len(states)}, actions {len(actions)}, pad_mask {len(real)})")
    if states.shape[1:] != (16,) or actions.shape[1:] != (9,) or images.ndim != 4 or images.shape[3] != 3:
        raise DataError(f"{path}: unexpected shapes states {states.shape}, actions {actions.shape}, "
                        f"images {images.shape}")
    images = images[real]
    if channel_order == "bgr":
        images = images[..., ::-1]
    elif channel_order != "rgb":
        raise DataError(f"channel_order must be 'bgr' or 'rgb', got {channel_order!r}")
    return {"images": np.ascontiguousarray(images, dtype=np.uint8), "states": states[real], "actions": actions[real],
            "extra": extra}


def import_aai4r(
    repo: Repository, path: str | Path, task: str | None = None, camera: str = "rear", channel_order: str = "bgr",
    fps: float = 30.0, round_index: int = 0,
) -> ImportReport:
    """Import one aai4r ``.h5`` file or every one under a folder (source ``"teleop"``).

    Args:
        task: task name; default the folder name (``<task>/batchN/rollout_k.h5`` -> ``<task>``).
        camera: camera name given to ``traj0/images``.
        channel_order: ``"bgr"`` (the authors' RealSense stream) or ``"rgb"``.
        fps: rate used to synthesise timestamps [Hz].
    """
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path} does not exist: no .h5 files to import")
    files = sorted(path.rglob("*.h5")) + sorted(path.rglob("*.hdf5")) if path.is_dir() else [path]
    if not files:
        raise DataError(f"no .h5 files under {path}")
    already = {r.metadata.get("import_sha256") for r in repo.episodes()}
    rep = ImportReport()
    for file in files:
        digest = sha256_file(file)
        if digest in already:
            rep.skipped.append(str(file))
            continue
        try:
            d = read_aai4r(file, channel_order)
        except DataError as e:
            log.error("%s", e)
            rep.failed.append((str(file), str(e)))
            continue
        meta = {"imported_from": str(file), "import_sha256": digest, "format": "aai4r",
                "timestamps_synthesised": True, "channel_order_in_source": channel_order, **d["extra"]}
        n = len(d["states"])
        try:
            with repo.begin_episode(task or _task_from_path(file), "teleop", round_index=round_index, metadata=meta,
                                    control_hz=fps) as w:
                for t in range(n):
                    w.append(Step(images={camera: d["images"][t]}, state=d["states"][t], action=d["actions"][t],
                                  timestamp=t / fps, done=t == n - 1))
                rep.imported.append(w.save(None))
        except DataError as e:  # e.g. a NaN state: this file is skipped, the others still import
            log.error("%s: %s", file, e)
            rep.failed.append((str(file), str(e)))
            continue
        already.add(digest)
    return rep
