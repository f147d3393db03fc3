"""Export a repository to the LeRobot dataset v3.0 layout (written directly: lerobot cannot be installed
beside this project's torch).

Written files (one chunk, one file each)::

    meta/info.json                     codebase_version "v3.0", fps, features, path templates, totals
    meta/stats.json                    per feature mean/std/min/max/count (images: per channel in [0, 1])
    meta/tasks.parquet                 task (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet
    data/chunk-000/file-000.parquet    observation.state, action, timestamp, frame_index, episode_index,
                                       index, task_index, next.done, intervention, wall_time, xi_hat,
                                       speed_factor
    videos/observation.images.<camera>/chunk-000/file-000.mp4  all episodes back to back

``timestamp`` is ``frame_index / fps`` as LeRobot requires for video lookup; the recorded clock is kept in
``wall_time`` [s from episode start], so an episode recorded at 25 Hz is not silently relabelled 30 Hz
(the achieved rates are also in ``meta/episodes`` as ``achieved_hz``).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from teleskill.data.repository import Repository
from teleskill.data.video import Mp4Writer, count_frames, pick_codec
from teleskill.errors import DataError
from teleskill.spaces import ACTION_NAMES, STATE_NAMES

log = logging.getLogger(__name__)
CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"


@dataclass
class LeRobotExport:
    """What was written: root folder, episodes, frames, fps, and decoded frames per video key."""

    root: Path
    episodes: int
    frames: int
    fps: int
    video_frames: dict[str, int]


def _scalar_feature(dtype: str) -> dict:
    return {"dtype": dtype, "shape": [1], "names": None}


def _stats(x: np.ndarray) -> dict:
    x = x.astype(np.float64)
    return {"mean": x.mean(0).tolist(), "std": x.std(0).tolist(), "min": x.min(0).tolist(),
            "max": x.max(0).tolist(), "count": [int(len(x))]}


def _fixed_list(pa, x: np.ndarray):
    return pa.FixedSizeListArray.from_arrays(pa.array(x.astype(np.float32).ravel()), x.shape[1])


def _tasks_table(pa, tasks: list[str]):
    """tasks.parquet as LeRobot's pandas writer lays it out: index ``task``, column ``task_index``."""
    meta = {"index_columns": ["task"], "column_indexes": [], "pandas_version": "2.2.0", "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
         "metadata": None},
        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
    ]}
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    return table.replace_schema_metadata({"pandas": json.dumps(meta)})


def export_lerobot(
    repo: Repository, out: str | Path, task: str | None = None, success_only: bool = False,
    robot_type: str = "ur3_robotiq_2f85",
) -> LeRobotExport:
    """Write the repository's episodes (filtered by ``task``; successful only if asked) to ``out``.

    Raises:
        DataError: no episodes match, ``out`` is not empty, the episodes' cameras or control rates differ,
            or a video does not decode to the recorded number of frames.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise DataError(f"{out} is not empty; export into a new folder")
    rows = repo.episodes(task=task, success=True if success_only else None)
    if not rows:
        raise DataError(f"no episodes to export from {repo.root} (task={task}, success_only={success_only})")
    if len({json.dumps(r.cameras, sort_keys=True) for r in rows}) > 1:
        raise DataError("episodes have different cameras or image sizes; export one task at a time with --task")
    rates = {r.control_hz for r in rows}
    if len(rates) > 1:
        raise DataError(f"episodes have different nominal control rates {sorted(rates)}; export them separately")
    fps = int(round(rates.pop()))
    for r in rows:
        if r.achieved_hz and abs(r.achieved_hz - fps) > 0.05 * fps:
            log.warning("episode %d was recorded at %.2f Hz, not %d Hz; its real clock is in wall_time",
                        r.id, r.achieved_hz, fps)
    cameras = rows[0].cameras
    tasks = sorted({r.task for r in rows})
    video_keys = {c: f"observation.images.{c}" for c in cameras}
    writers = {c: Mp4Writer(out / VIDEO_PATH.format(video_key=k, chunk_index=0, file_index=0), fps, *cameras[c][:2])
               for c, k in video_keys.items()}
    cols: dict[str, list[np.ndarray]] = {k: [] for k in (
        "observation.state", "action", "timestamp", "frame_index", "episode_index", "index", "task_index",
        "next.done", "intervention", "wall_time", "xi_hat", "speed_factor")}
    ep_rows: list[dict] = []
    image_sums = {c: [] for c in cameras}
    start = 0
    try:
        for k, row in enumerate(rows):
            ep = repo.load(row.id)
            n = len(ep)
            for c, w in writers.items():
                for img in ep.images[c]:
                    w.write(img)
                image_sums[c].append(ep.images[c][:: max(n // 10, 1)].reshape(-1, 3) / 255.0)
            cols["observation.state"].append(ep.state)
            cols["action"].append(ep.action)
            cols["timestamp"].append(np.arange(n) / fps)
            cols["frame_index"].append(np.arange(n))
            cols["episode_index"].append(np.full(n, k))
            cols["index"].append(np.arange(start, start + n))
            cols["task_index"].append(np.full(n, tasks.index(row.task)))
            cols["next.done"].append(ep.done)
            cols["intervention"].append(ep.intervention)
            cols["wall_time"].append(ep.timestamp - ep.timestamp[0])
            cols["xi_hat"].append(ep.xi_hat)
            cols["speed_factor"].append(ep.speed_factor)
            rec = {"episode_index": k, "tasks": [row.task], "length": n, "data/chunk_index": 0, "data/file_index": 0,
                   "dataset_from_index": start, "dataset_to_index": start + n, "meta/episodes/chunk_index": 0,
                   "meta/episodes/file_index": 0, "source_episode_id": row.id, "source": row.source,
                   "round": row.round, "success": row.success, "achieved_hz": row.achieved_hz}
            for key in video_keys.values():
                rec |= {f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                        f"videos/{key}/from_timestamp": start / fps, f"videos/{key}/to_timestamp": (start + n) / fps}
            ep_rows.append(rec)
            start += n
    finally:
        for w in writers.values():
            w.close()
    data = {k: np.concatenate(v) for k, v in cols.items()}
    table = pa.table({
        "observation.state": _fixed_list(pa, data["observation.state"]),
        "action": _fixed_list(pa, data["action"]),
        "timestamp": pa.array(data["timestamp"].astype(np.float32)),
        **{k: pa.array(data[k].astype(np.int64)) for k in ("frame_index", "episode_index", "index", "task_index")},
        "next.done": pa.array(data["next.done"].astype(bool)),
        "intervention": pa.array(data["intervention"].astype(bool)),
        "wall_time": pa.array(data["wall_time"].astype(np.float64)),
        "xi_hat": pa.array(data["xi_hat"].astype(np.float32)),
        "speed_factor": pa.array(data["speed_factor"].astype(np.float32)),
    })
    (out / "data/chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(table, out / DATA_PATH.format(chunk_index=0, file_index=0))
    (out / "meta/episodes/chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), out / EPISODES_PATH)
    pq.write_table(_tasks_table(pa, tasks), out / "meta/tasks.parquet")
    features = {
        "observation.state": {"dtype": "float32", "shape": [16], "names": STATE_NAMES},
        "action": {"dtype": "float32", "shape": [9], "names": ACTION_NAMES},
        **{key: {"dtype": "video", "shape": cameras[c], "names": ["height", "width", "channels"],
                 "info": {"video.height": cameras[c][0], "video.width": cameras[c][1],
                          "video.codec": "h264" if pick_codec() == "libx264" else "mpeg4",
                          "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                          "video.channels": 3, "has_audio": False}}
           for c, key in video_keys.items()},
        "timestamp": _scalar_feature("float32"),
        "frame_index": _scalar_feature("int64"),
        "episode_index": _scalar_feature("int64"),
        "index": _scalar_feature("int64"),
        "task_index": _scalar_feature("int64"),
        "next.done": _scalar_feature("bool"),
        "intervention": _scalar_feature("bool"),
        "wall_time": _scalar_feature("float64"),
        "xi_hat": _scalar_feature("float32"),
        "speed_factor": _scalar_feature("float32"),
    }
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": robot_type, "total_episodes": len(rows),
        "total_frames": start, "total_tasks": len(tasks), "chunks_size": 1000, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200, "fps": fps, "splits": {"train": f"0:{len(rows)}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features,
    }
    (out / "meta/info.json").write_text(json.dumps(info, indent=2))
    stats = {k: _stats(data[k].reshape(len(data[k]), -1)) for k in ("observation.state", "action")}
    for c, key in video_keys.items():
        px = np.concatenate(image_sums[c])
        s = _stats(px)
        stats[key] = {m: ([[[v]] for v in s[m]] if m != "count" else s[m]) for m in s}
    (out / "meta/stats.json").write_text(json.dumps(stats, indent=2))
    decoded = {}
    for key in video_keys.values():
        decoded[key] = count_frames(out / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0))
        if decoded[key] != start:
            raise DataError(f"{out}: video {key} decodes to {decoded[key]} frames, expected {start}")
    return LeRobotExport(out, len(rows), start, fps, decoded)
