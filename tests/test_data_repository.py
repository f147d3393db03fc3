"""Repository: save/discard, catalog queries, labels, delete, check/reindex, crash and concurrency safety."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from teleskill.data import Repository, Step
from teleskill.data.synthetic import synthetic_steps
from teleskill.errors import DataError


def record(repo: Repository, n: int = 12, task: str = "pouring", source: str = "teleop", success=True, **kw) -> int:
    with repo.begin_episode(task, source, **kw) as w:
        for s in synthetic_steps(n, cameras=("rear", "front")):
            w.append(s)
        return w.save(success)


def test_save_load_roundtrip(tmp_path):
    repo = Repository(tmp_path)
    steps = list(synthetic_steps(15, cameras=("rear", "front")))
    steps[4].actor, steps[4].intervention, steps[4].xi, steps[4].clipped = "correction", True, 3.5, np.eye(6)[2] > 0
    with repo.begin_episode("pouring", "teleop", round_index=2, seed=7, metadata={"operator": "a"}) as w:
        for s in steps:
            w.append(s)
        eid = w.save(None, metadata={"failure": "none"})
    ep = repo.load(eid)
    assert len(ep) == 15
    np.testing.assert_array_equal(ep.images["front"], np.stack([s.images["front"] for s in steps]))
    np.testing.assert_allclose(ep.state, np.stack([s.state for s in steps]))
    np.testing.assert_allclose(ep.action, np.stack([s.action for s in steps]))
    assert ep.actor[4] == "correction" and ep.actor[3] == "operator"
    assert ep.intervention[4] and not ep.intervention[3] and ep.xi[4] == 3.5 and np.isnan(ep.xi[3])
    assert ep.clipped[4].tolist() == [False, False, True, False, False, False]
    assert bool(ep.done[-1]) and not ep.done[:-1].any()
    assert ep.info.seed == 7 and ep.info.round == 2 and ep.info.success is None
    assert ep.info.metadata == {"operator": "a", "failure": "none"}
    assert ep.info.achieved_hz == pytest.approx(30.0)
    row = repo.row(eid)
    assert row.length == 15 and row.n_interventions == 1 and row.cameras["rear"] == [48, 64, 3]
    import h5py

    with h5py.File(repo.path_of(eid)) as f:
        assert f["images/rear"].attrs["channel_order"] == "RGB"
        assert f["images/rear"].compression == "gzip"


def test_cadence_reports_the_achieved_rate_not_the_nominal(tmp_path):
    repo = Repository(tmp_path)
    with repo.begin_episode("pouring", "teleop", control_hz=30.0) as w:
        for s in synthetic_steps(26, hz=25.0):
            w.append(s)
        eid = w.save(True)
    row = repo.row(eid)
    assert row.achieved_hz == pytest.approx(25.0)
    assert row.ticks_over_budget == 25 and row.control_hz == 30.0


def test_discard_and_exception_leave_nothing(tmp_path):
    repo = Repository(tmp_path)
    w = repo.begin_episode("pouring", "teleop")
    w.append(next(synthetic_steps(3)))
    w.discard()
    with pytest.raises(RuntimeError), repo.begin_episode("pouring", "teleop") as w2:
        w2.append(next(synthetic_steps(3)))
        raise RuntimeError("operator pressed reset")
    assert repo.episodes() == []
    assert list((tmp_path / "episodes").rglob("*.*")) == []
    assert repo.check().ok


def test_bad_steps_are_refused_and_the_episode_survives(tmp_path):
    repo = Repository(tmp_path)
    steps = list(synthetic_steps(4))
    with repo.begin_episode("pouring", "teleop") as w:
        w.append(steps[0])
        nan = Step(images=steps[1].images, state=np.full(16, np.nan), action=steps[1].action, timestamp=1e4)
        with pytest.raises(DataError, match="finite"):
            w.append(nan)
        with pytest.raises(DataError, match="timestamp"):
            w.append(steps[0])
        with pytest.raises(DataError, match="cameras"):
            w.append(Step(images={}, state=steps[1].state, action=steps[1].action, timestamp=steps[1].timestamp))
        for s in steps[1:]:
            w.append(s)
        eid = w.save(True)
    assert len(repo.load(eid)) == 4


def test_queries_labels_delete(tmp_path):
    repo = Repository(tmp_path)
    a = record(repo, task="pouring", round_index=0, success=True)
    b = record(repo, task="pick_place", source="correction", round_index=1, success=False)
    c = record(repo, task="pouring", source="autonomous", round_index=1, success=None)
    assert [r.id for r in repo.episodes(task="pouring")] == [a, c]
    assert [r.id for r in repo.episodes(round_index=1, source="correction")] == [b]
    assert [r.id for r in repo.episodes(success=False)] == [b]
    repo.set_success(c, True)
    assert repo.load(c).info.success is True
    moved = repo.delete(a)
    assert moved.exists() and "trash" in str(moved)
    assert [r.id for r in repo.episodes()] == [b, c]
    assert record(repo) > c  # ids are never reused
    # the labels survive a catalog rebuild from the files
    os.remove(tmp_path / "catalog.sqlite")
    for suffix in ("-wal", "-shm"):
        Path(str(tmp_path / "catalog.sqlite") + suffix).unlink(missing_ok=True)
    repo2 = Repository(tmp_path)
    rep = repo2.reindex()
    assert rep.catalogued == 3 and not rep.unreadable
    assert {r.id: r.success for r in repo2.episodes()} == {b: False, c: True, c + 1: True}
    assert repo2.check().ok


def test_truncated_file_is_named_by_check_and_load(tmp_path):
    repo = Repository(tmp_path)
    good = record(repo)
    bad = record(repo)
    path = repo.path_of(bad)
    with open(path, "r+b") as f:
        f.truncate(path.stat().st_size // 2)
    rep = Repository(tmp_path).check()
    assert not rep.ok
    assert repo.row(bad).path in rep.size_mismatches
    assert any(p == repo.row(bad).path for p, _ in rep.unreadable)
    with pytest.raises(DataError, match=path.name):
        repo.load(bad)
    assert len(repo.load(good)) == 12


def test_corrupt_bytes_found_by_checksum(tmp_path):
    repo = Repository(tmp_path)
    eid = record(repo)
    path = repo.path_of(eid)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    assert repo.row(eid).path in repo.check().checksum_mismatches


_CHILD = textwrap.dedent(
    """
    import sys, time
    from teleskill.data import Repository
    from teleskill.data.synthetic import synthetic_steps
    repo = Repository(sys.argv[1])
    mode = sys.argv[2]
    if mode == "crash":
        for _ in range(2):
            with repo.begin_episode("pouring", "teleop") as w:
                for s in synthetic_steps(20, cameras=("rear", "front")):
                    w.append(s)
                w.save(True)
        w = repo.begin_episode("pouring", "teleop")
        for s in synthetic_steps(30, cameras=("rear", "front")):
            w.append(s)
        print("RECORDING", flush=True)
        time.sleep(60)
    else:
        for i in range(int(sys.argv[3])):
            with repo.begin_episode("pick_place", "teleop", metadata={"worker": mode, "i": i}) as w:
                for s in synthetic_steps(8, seed=i):
                    w.append(s)
                w.save(i % 2 == 0)
    """
)


def _child(tmp_path: Path, *args: str) -> subprocess.Popen:
    script = tmp_path / "child.py"
    script.write_text(_CHILD)
    return subprocess.Popen([sys.executable, str(script), str(tmp_path / "repo"), *args], stdout=subprocess.PIPE,
                            text=True)


def test_kill_9_mid_episode_loses_only_that_episode(tmp_path):
    proc = _child(tmp_path, "crash")
    try:
        assert proc.stdout.readline().strip() == "RECORDING"
        time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    repo = Repository(tmp_path / "repo")
    assert len(repo.open_report.abandoned_partials) == 1
    rows = repo.episodes()
    assert len(rows) == 2
    for r in rows:
        assert len(repo.load(r.id)) == 20
    rep = repo.check()
    assert not rep.missing_files and not rep.checksum_mismatches and not rep.unreadable
    assert repo.catalog.integrity_ok()
    fixed = repo.reindex()
    assert len(fixed.removed_partials) == 1 and fixed.catalogued == 2
    assert repo.check().ok
    assert record(repo) == 4  # the killed episode's id is not reused


def test_two_concurrent_writer_processes(tmp_path):
    Repository(tmp_path / "repo").close()
    procs = [_child(tmp_path, name, "6") for name in ("w1", "w2")]
    for p in procs:
        assert p.wait(timeout=120) == 0
    repo = Repository(tmp_path / "repo")
    rows = repo.episodes()
    assert len(rows) == 12 and len({r.id for r in rows}) == 12
    assert sorted((r.metadata["worker"], r.metadata["i"]) for r in rows) == sorted(
        (w, i) for w in ("w1", "w2") for i in range(6))
    assert repo.catalog.integrity_ok()
    assert repo.check().ok
    assert all(len(repo.load(r.id)) == 8 for r in rows)


def test_complete_partial_is_recovered_by_reindex(tmp_path):
    repo = Repository(tmp_path)
    eid = record(repo)
    path = repo.path_of(eid)
    # simulate a crash after fsync, before rename: the complete file still has its partial name
    os.replace(path, path.with_name(path.name + ".partial"))
    repo.catalog.remove(eid)
    rep = repo.reindex()
    assert rep.recovered_partials == [str(path.relative_to(tmp_path))]
    assert [r.id for r in repo.episodes()] == [eid]
    assert json.loads(path.with_name(f"ep_{eid:06d}.labels.json").read_text()) == {"success": True}
    assert repo.check().ok


def test_open_requires_existing_repo_when_not_creating(tmp_path):
    with pytest.raises(DataError, match="not a teleskill repository"):
        Repository(tmp_path / "nope", create=False)


def test_a_second_collection_into_one_repository_is_refused_by_name(tmp_path):
    """Issue 19 item 7: two collections with overlapping seeds recorded each seed twice. The repository
    now has one claimed writer: a collection started while another process holds it is refused."""
    from teleskill.operator.collect import CollectConfig, collect

    root = tmp_path / "repo"
    Repository(root).close()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from teleskill.data.repository import Repository; "
         "r = Repository(sys.argv[1]); r.claim_writer('teleskill collect pouring'); print('held', flush=True); "
         "time.sleep(60)", str(root)], stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(DataError, match=rf"being written by pid {holder.pid} \(teleskill collect pouring"):
            collect(root, CollectConfig(task="pouring", episodes=2, workers=1, image_size=16), progress=False)
    finally:
        holder.kill()
        holder.wait(timeout=10)
    with Repository(root) as repo:
        assert repo.episodes() == []  # refused before recording anything
        repo.claim_writer("after the holder died")  # kill -9 released the flock
        with Repository(root) as other, pytest.raises(DataError, match="after the holder died"):
            other.claim_writer("a second writer in this process")
    with Repository(root) as repo:
        repo.claim_writer("after close")  # close() released it
