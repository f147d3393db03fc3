"""One episode as one HDF5 file: streaming writer of a partial file, and a validating reader.

See :mod:`teleskill.data.schema` for the layout. Files are written as ``<name>.partial`` beside
their final name and renamed by :mod:`teleskill.data.recorder` once complete and fsynced.
"""

from __future__ import annotations

import json
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.data.schema import ACTORS, CHANNEL_ORDER, SCHEMA_VERSION, STEP_FIELD_DEFAULTS, STEP_FIELDS
from teleskill.errors import DataError

PARTIAL_SUFFIX = ".partial"
LOCK_SUFFIX = ".lock"
LABELS_SUFFIX = ".labels.json"
_GROW = 256  # image datasets grow in blocks of this many frames


@dataclass
class EpisodeInfo:
    """Episode-level attributes (from the file, the label sidecar or the catalog)."""

    episode_id: int
    task: str
    source: str
    round: int
    seed: int | None
    success: bool | None
    control_hz: float
    achieved_hz: float
    ticks_over_budget: int
    max_dt_s: float
    mode_sequence: list[str]
    software_version: str
    created_unix: float
    cameras: dict[str, list[int]]
    metadata: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION


@dataclass
class Episode:
    """A loaded episode: per-step arrays (T steps) and its :class:`EpisodeInfo`.

    ``images[camera]`` is uint8 (T, H, W, 3) RGB; ``actor`` is a list of T strings; the other arrays
    follow :data:`teleskill.data.schema.STEP_FIELDS`.
    """

    info: EpisodeInfo
    path: Path
    images: dict[str, np.ndarray]
    state: np.ndarray
    action: np.ndarray
    done: np.ndarray
    timestamp: np.ndarray
    sim_time: np.ndarray
    actor: list[str]
    clipped: np.ndarray
    xi: np.ndarray
    xi_hat: np.ndarray
    speed_factor: np.ndarray
    intervention: np.ndarray
    hold: np.ndarray

    def __len__(self) -> int:
        return int(self.state.shape[0])


def compress_frame(image: np.ndarray, level: int) -> bytes | np.ndarray:
    """The chunk payload of one (H, W, 3) uint8 frame as HDF5's gzip filter stores it.

    Returns zlib (deflate) bytes for ``level`` 1..9, or the frame's raw bytes as a flat uint8 array for
    level 0 (no copy when ``image`` is C-contiguous). ``zlib.compress`` releases the GIL, so background
    threads can compress while the control loop runs.
    """
    flat = np.ascontiguousarray(image).reshape(-1)
    return flat if level == 0 else zlib.compress(flat, level)


class PartialEpisodeFile:
    """A ``.partial`` HDF5 file being written: images stream in, the rest is written by :meth:`finish`.

    :meth:`write_frame` may be called from several threads and in any frame order. A frame can be stored
    unfiltered inside a gzip dataset (its chunk's filter mask skips gzip); libhdf5 readers decode such
    chunks transparently, so the layout and the read-back are the same as for all-gzip files.

    Args:
        path: the partial file's path (ends with ``.partial``).
        gzip_level: 1..9 for gzip chunks, 0 for uncompressed images.
    """

    def __init__(self, path: Path, gzip_level: int = 1) -> None:
        import h5py

        self.path = path
        self.gzip_level = gzip_level
        self._f = h5py.File(path, "w", libver="latest")
        self._f.attrs["complete"] = False
        self._images = self._f.create_group("images")
        self._frames: dict[str, set[int]] = {}
        self._lock = threading.Lock()
        self.raw_frames = 0
        self.gzip_frames = 0

    def write_frame(self, camera: str, index: int, payload: bytes | np.ndarray, shape: tuple[int, int, int],
                    gzipped: bool = True) -> None:
        """Store frame ``index`` of ``camera`` (thread-safe, any order, each index once).

        Args:
            camera: camera name (the dataset ``/images/<camera>``).
            index: step index of the frame.
            payload: :func:`compress_frame` output; with ``gzipped=False`` the frame's raw bytes.
            shape: (H, W, 3) of the frame [pixels].
            gzipped: False stores ``payload`` raw (uncompressed) in a gzip dataset (filter mask bit 0 set).
        """
        mask = 0 if gzipped or not self.gzip_level else 1
        with self._lock:
            if camera not in self._images:
                opts = {"compression": "gzip", "compression_opts": self.gzip_level} if self.gzip_level else {}
                ds = self._images.create_dataset(
                    camera, shape=(_GROW, *shape), maxshape=(None, *shape), chunks=(1, *shape), dtype=np.uint8,
                    **opts,
                )
                ds.attrs["channel_order"] = CHANNEL_ORDER
                self._frames[camera] = set()
            ds = self._images[camera]
            if index in self._frames[camera]:
                raise DataError(f"{self.path}: frame {index} of camera {camera!r} was written twice")
            if index >= ds.shape[0]:
                ds.resize(index + _GROW, axis=0)
            ds.id.write_direct_chunk((index, 0, 0, 0), payload, filter_mask=mask)
            self._frames[camera].add(index)
            if mask:
                self.raw_frames += 1
            else:
                self.gzip_frames += 1

    def finish(self, arrays: dict[str, np.ndarray], attrs: dict[str, Any]) -> None:
        """Write the per-step arrays and attributes, mark complete, close (fsync is the caller's)."""
        n = len(arrays["state"])
        for cam, ds in self._images.items():
            got = self._frames.get(cam, set())
            if got != set(range(n)):
                raise DataError(f"{self.path}: camera {cam!r} has {len(got)} frames, expected frames 0..{n - 1}; "
                                "the episode cannot be saved, discard it")
            ds.resize(n, axis=0)
        for name, dtype in STEP_FIELDS.items():
            data = arrays[name] if name in arrays or name not in STEP_FIELD_DEFAULTS else \
                np.full(n, STEP_FIELD_DEFAULTS[name])
            self._f.create_dataset(name, data=np.asarray(data, dtype=dtype))
        for k, v in attrs.items():
            self._f.attrs[k] = v
        self._f.attrs["actor_names"] = json.dumps(list(ACTORS))
        self._f.attrs["complete"] = True
        self._f.close()

    def abandon(self) -> None:
        """Close without marking complete (the caller deletes the file)."""
        try:
            self._f.close()
        except Exception:  # noqa: BLE001 - closing a half-written file must not mask the original error
            pass


def _opt_int(v: Any) -> int | None:
    v = int(v)
    return None if v < 0 else v


def read_info(f: Any, path: Path, success: bool | None = None) -> EpisodeInfo:
    """Episode attributes of an open h5py file; DataError if the file is incomplete or too new."""
    a = f.attrs
    if not bool(a.get("complete", False)):
        raise DataError(f"{path}: episode file is incomplete (the recorder stopped before saving); "
                        "run `teleskill data check --reindex` to clean up")
    version = int(a.get("schema_version", -1))
    if version < 1 or version > SCHEMA_VERSION:
        raise DataError(f"{path}: schema version {version} is not supported by this teleskill "
                        f"(supports 1..{SCHEMA_VERSION}); upgrade teleskill")
    return EpisodeInfo(
        episode_id=int(a["episode_id"]),
        task=str(a["task"]),
        source=str(a["source"]),
        round=int(a["round"]),
        seed=_opt_int(a["seed"]),
        success=success,
        control_hz=float(a["control_hz"]),
        achieved_hz=float(a["achieved_hz"]),
        ticks_over_budget=int(a["ticks_over_budget"]),
        max_dt_s=float(a["max_dt_s"]),
        mode_sequence=json.loads(a["mode_sequence"]),
        software_version=str(a["software_version"]),
        created_unix=float(a["created_unix"]),
        cameras=json.loads(a["cameras"]),
        metadata=json.loads(a["metadata"]),
        schema_version=version,
    )


def read_labels(path: Path) -> dict[str, Any]:
    """The label sidecar of episode file ``path`` (``{}`` when there is none)."""
    side = path.with_name(path.name.removesuffix(".h5") + LABELS_SUFFIX)
    if not side.exists():
        return {}
    try:
        return json.loads(side.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"{side}: label file is unreadable ({e}); delete it and relabel with "
                        "`teleskill data` or Repository.set_success") from e


def labels_path(path: Path) -> Path:
    """Where the label sidecar of episode file ``path`` lives."""
    return path.with_name(path.name.removesuffix(".h5") + LABELS_SUFFIX)


def read_episode_info(path: Path) -> EpisodeInfo:
    """Attributes only (cheap); DataError naming the file if it is unreadable or incomplete."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            info = read_info(f, path, read_labels(path).get("success"))
    except DataError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise DataError(f"{path}: episode file is unreadable or truncated ({e}); run `teleskill data check`") from e
    return info


def read_episode(path: Path, cameras: list[str] | None = None) -> Episode:
    """Load an episode file completely (images of ``cameras``, all when None).

    Raises:
        DataError: naming the file when it is missing, truncated, incomplete or inconsistent.
    """
    import h5py

    if not path.exists():
        raise DataError(f"{path}: episode file is missing; run `teleskill data check --reindex`")
    try:
        with h5py.File(path, "r") as f:
            info = read_info(f, path, read_labels(path).get("success"))
            n_steps = len(f["state"])
            arrays = {name: f[name][()] if name in f or name not in STEP_FIELD_DEFAULTS else
                      np.full(n_steps, STEP_FIELD_DEFAULTS[name], dtype=dtype) for name, dtype in STEP_FIELDS.items()}
            names = json.loads(f.attrs["actor_names"])
            wanted = list(f["images"].keys()) if cameras is None else cameras
            images = {}
            for cam in wanted:
                if cam not in f["images"]:
                    raise DataError(f"{path}: no camera {cam!r}; it has {sorted(f['images'].keys())}")
                images[cam] = f["images"][cam][()]
    except DataError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise DataError(f"{path}: episode file is unreadable or truncated ({e}); run `teleskill data check`") from e
    n = len(arrays["state"])
    bad = [k for k, v in {**arrays, **images}.items() if len(v) != n]
    if bad:
        raise DataError(f"{path}: datasets {bad} do not have {n} steps like 'state'; the file is corrupt")
    actor = [names[int(i)] for i in arrays.pop("actor")]
    return Episode(info=info, path=path, images=images, actor=actor, **arrays)
