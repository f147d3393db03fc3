"""Recorder keeping up: raw fallback inside gzip datasets, bounded pending frames, writer failures, niced gzip."""

import os
import threading
import time

import h5py
import numpy as np
import pytest

from teleskill.data import Repository
from teleskill.data.episode_file import PartialEpisodeFile, compress_frame, read_episode
from teleskill.data.recorder import RecorderConfig
from teleskill.data.synthetic import synthetic_image, synthetic_steps
from teleskill.errors import ConfigError, DataError

CAMS = ("rear", "front")


def noisy_steps(n: int, seed: int = 0):
    """Steps with two noisy 48x64 cameras (every frame different)."""
    rng = np.random.default_rng(seed)
    steps = list(synthetic_steps(n, cameras=()))
    for t, s in enumerate(steps):
        s.images = {c: synthetic_image(t + 3 * i, 48, 64, noise=40, rng=rng) for i, c in enumerate(CAMS)}
    return steps


def assert_frames_equal(path, steps):
    ep = read_episode(path)
    for c in CAMS:
        np.testing.assert_array_equal(ep.images[c], np.stack([s.images[c] for s in steps]))


def chunk_masks(path, camera):
    with h5py.File(path, "r") as f:
        ds = f["images"][camera]
        assert ds.compression == "gzip"
        return [ds.id.read_direct_chunk((i, 0, 0, 0))[0] for i in range(ds.shape[0])]


def test_mixed_raw_and_gzip_chunks_read_back_bit_exact_in_any_order(tmp_path):
    frames = [synthetic_image(t, 48, 64, noise=30) for t in range(6)]
    f = PartialEpisodeFile(tmp_path / "ep.h5.partial", gzip_level=1)
    for i in (3, 0, 5, 1, 4, 2):  # out of order, as parallel writers deliver them
        raw = i % 2 == 1
        f.write_frame("rear", i, compress_frame(frames[i], 0 if raw else 1), frames[i].shape, gzipped=not raw)
    with pytest.raises(DataError, match="written twice"):
        f.write_frame("rear", 2, compress_frame(frames[2], 1), frames[2].shape)
    assert (f.raw_frames, f.gzip_frames) == (3, 3)
    steps = list(synthetic_steps(6, cameras=()))
    arrays = {k: np.asarray([getattr(s, k) if k != "actor" else 0 for s in steps]) for k in
              ("state", "action", "done", "timestamp", "xi", "xi_hat", "speed_factor", "intervention", "clipped")}
    arrays["sim_time"] = np.full(6, np.nan)
    arrays["actor"] = np.zeros(6, np.int8)
    attrs = {"schema_version": 1, "episode_id": 1, "task": "pouring", "source": "teleop", "round": 0, "seed": -1,
             "control_hz": 30.0, "achieved_hz": 30.0, "ticks_over_budget": 0, "max_dt_s": 0.0,
             "mode_sequence": "[]", "software_version": "t", "created_unix": 0.0, "metadata": "{}",
             "cameras": "{}"}
    f.finish(arrays, attrs)
    assert chunk_masks(tmp_path / "ep.h5.partial", "rear") == [0, 1, 0, 1, 0, 1]
    ep = read_episode(tmp_path / "ep.h5.partial")
    np.testing.assert_array_equal(ep.images["rear"], np.stack(frames))


def test_missing_frame_refuses_to_finish(tmp_path):
    f = PartialEpisodeFile(tmp_path / "ep.h5.partial")
    img = synthetic_image(0, 8, 8)
    f.write_frame("rear", 1, compress_frame(img, 1), img.shape)
    with pytest.raises(DataError, match="expected frames 0..1"):
        f.finish({"state": np.zeros((2, 16))}, {})
    f.abandon()


def test_all_raw_when_no_gzip_threads_and_gzip_when_keeping_up(tmp_path):
    steps = noisy_steps(10)
    raw_repo = Repository(tmp_path / "raw", recorder=RecorderConfig(gzip_threads=0))
    with raw_repo.begin_episode("pouring", "teleop") as w:
        for s in steps:
            w.append(s)
        eid = w.save(True)
        assert (w.raw_frames, w.gzip_frames) == (20, 0)
    assert set(chunk_masks(raw_repo.path_of(eid), "rear")) == {1}
    assert_frames_equal(raw_repo.path_of(eid), steps)

    gz_repo = Repository(tmp_path / "gz", recorder=RecorderConfig(gzip_threads=2))
    with gz_repo.begin_episode("pouring", "teleop") as w:
        for s in steps:
            w.append(s)
            deadline = time.monotonic() + 5.0  # let the writers catch up: a slow recording gzips its frames
            while w.raw_frames + w.gzip_frames < 2 * len(w) and time.monotonic() < deadline:
                time.sleep(0.005)
        eid = w.save(True)
        assert w.gzip_frames > 0 and w.raw_frames + w.gzip_frames == 20
    assert 0 in chunk_masks(gz_repo.path_of(eid), "front")
    assert_frames_equal(gz_repo.path_of(eid), steps)
    assert gz_repo.check().ok and raw_repo.check().ok


def _stall_writes(writer):
    """Make the writer's file block every frame write until the returned event is set."""
    go = threading.Event()
    real = writer._file.write_frame

    def slow(*args, **kw):
        go.wait(30)
        real(*args, **kw)

    writer._file.write_frame = slow
    return go


def test_full_backlog_refuses_the_step_then_recovers(tmp_path):
    steps = noisy_steps(8)
    step_mib = 2 * steps[0].images["rear"].nbytes / 2**20
    cfg = RecorderConfig(gzip_threads=1, max_pending_mb=3.5 * step_mib, full_wait_s=0.05)
    repo = Repository(tmp_path, recorder=cfg)
    with repo.begin_episode("pouring", "teleop") as w:
        go = _stall_writes(w)
        for s in steps[:3]:  # the stalled writer does not block append() while there is room
            w.append(s)
        with pytest.raises(DataError, match="disk cannot keep up"):
            w.append(steps[3])
        assert len(w) == 3  # nothing of the refused step was recorded
        assert w.max_pending_bytes <= cfg.max_pending_mb * 2**20
        go.set()
        for s in steps[3:]:
            w.append(s)
        eid = w.save(True)
    assert_frames_equal(repo.path_of(eid), steps)


def test_save_waits_for_frames_still_pending(tmp_path):
    steps = noisy_steps(6)
    repo = Repository(tmp_path)
    with repo.begin_episode("pouring", "teleop") as w:
        go = _stall_writes(w)
        for s in steps:
            w.append(s)
        threading.Timer(0.2, go.set).start()
        eid = w.save(True)
    assert_frames_equal(repo.path_of(eid), steps)
    assert repo.check().ok


def test_discard_with_pending_frames_leaves_nothing(tmp_path):
    repo = Repository(tmp_path)
    w = repo.begin_episode("pouring", "teleop")
    go = _stall_writes(w)
    for s in noisy_steps(4):
        w.append(s)
    threading.Timer(0.1, go.set).start()
    w.discard()
    assert list((tmp_path / "episodes").rglob("*.*")) == []
    assert repo.episodes() == [] and repo.check().ok


def test_write_failure_is_reported_and_the_episode_discarded(tmp_path):
    repo = Repository(tmp_path)
    steps = noisy_steps(100)
    w = repo.begin_episode("pouring", "teleop")

    def broken(*args, **kw):
        raise OSError(28, "No space left on device")

    w._file.write_frame = broken
    w.append(steps[0])
    deadline = time.monotonic() + 10.0
    with pytest.raises(DataError, match="No space left"):
        while time.monotonic() < deadline:
            w.append(steps[len(w)])
            time.sleep(0.01)
    with pytest.raises(DataError, match="discarded"):
        w.save(True)
    assert repo.episodes() == [] and list((tmp_path / "episodes").rglob("*.h5*")) == []


def test_gzip_threads_run_niced(tmp_path):
    repo = Repository(tmp_path, recorder=RecorderConfig(gzip_threads=1, gzip_nice=7))
    base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    with repo.begin_episode("pouring", "teleop") as w:
        tid = w._gzippers[0].native_id
        deadline = time.monotonic() + 5.0
        while os.getpriority(os.PRIO_PROCESS, tid) != min(base + 7, 19) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert os.getpriority(os.PRIO_PROCESS, tid) == min(base + 7, 19)
        assert os.getpriority(os.PRIO_PROCESS, w._writer.native_id) == base
        w.discard()


@pytest.mark.parametrize("bad", [{"gzip_threads": -1}, {"max_pending_mb": 0}, {"full_wait_s": -1.0},
                                 {"compress_backlog_steps": -2}])
def test_bad_recorder_config_is_refused(bad):
    with pytest.raises(ConfigError):
        RecorderConfig(**bad)
