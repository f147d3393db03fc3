"""teleskill.parallel without Ray: the local backend's order, retries after a killed worker, Ctrl-C, and
that the local path never imports ray."""

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from teleskill.errors import ConfigError, WorkerLostError
from teleskill.parallel import LocalBackend, TrialsInterrupted, WorkerSpec, make_backend, run_trials
from teleskill.parallel.transfer import pack_dir, unpack_dir


class Square:
    """A worker: item -> (item, item**2, pid); on ``kill`` items it SIGKILLs its own process the first time."""

    def __init__(self, marker_dir: str = "", kill: tuple = ()) -> None:
        self.marker_dir, self.kill = marker_dir, kill

    def run(self, item: int) -> tuple:
        marker = Path(self.marker_dir) / f"killed_{item}"
        if item in self.kill and not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return item, item * item, os.getpid()


def test_local_pool_returns_every_item_once_in_order():
    run = run_trials([3, 1, 2, 5], WorkerSpec(Square), LocalBackend(2), progress=False)
    assert [r[:2] for r in run.results] == [(3, 9), (1, 1), (2, 4), (5, 25)]
    assert run.retries == 0 and run.backend == "local" and run.workers == 2
    assert len({r[2] for r in run.results} - {os.getpid()}) >= 1  # ran in worker processes


class Closing(Square):
    """A worker that leaves a ``closed_<pid>`` marker when it is closed."""

    def close(self) -> None:
        (Path(self.marker_dir) / f"closed_{os.getpid()}").touch()


def test_pool_workers_are_closed_when_their_process_ends(tmp_path):
    run = run_trials(list(range(6)), WorkerSpec(Closing, (str(tmp_path),)), LocalBackend(2), progress=False)
    pids = {r[2] for r in run.results}
    assert pids and os.getpid() not in pids
    closed = {p.name for p in tmp_path.glob("closed_*")}
    assert closed >= {f"closed_{pid}" for pid in pids} and len(closed) == 2  # both pool processes, idle or not


def test_one_worker_runs_in_process():
    run = run_trials([1, 2], WorkerSpec(Square), make_backend("local", 1), progress=False)
    assert {r[2] for r in run.results} == {os.getpid()}


def test_killed_local_worker_has_its_item_rerun_once(tmp_path):
    items = list(range(6))
    run = run_trials(items, WorkerSpec(Square, (str(tmp_path), (2,))), LocalBackend(2), progress=False)
    assert [r[0] for r in run.results] == items  # each item exactly once, in order
    assert (tmp_path / "killed_2").exists() and run.retries >= 1  # the pool's other in-flight item re-runs too
    # an item whose worker always dies is given up with a clear error after max_retries
    class_always = WorkerSpec(Square, (str(tmp_path / "never"), (1,)), max_retries=0)
    (tmp_path / "never").mkdir()
    with pytest.raises(WorkerLostError, match="died"):
        run_trials([0, 1], class_always, LocalBackend(2), progress=False)


class Scratch:
    """A worker that writes a scratch folder per item; on ``kill`` items it SIGKILLs itself the first time, its
    scratch folder left behind (the path noted in the marker first)."""

    def __init__(self, marker_dir: str, kill: tuple = ()) -> None:
        self.marker_dir, self.kill = marker_dir, kill

    def run(self, item: int) -> str:
        folder = tempfile.mkdtemp(prefix="scratch-")
        (Path(folder) / "half_written").write_text("x")
        marker = Path(self.marker_dir) / f"killed_{item}"
        if item in self.kill and not marker.exists():
            marker.write_text(folder)
            os.kill(os.getpid(), signal.SIGKILL)
        return folder


def test_a_killed_workers_scratch_files_are_removed_with_the_pool(tmp_path):
    run = run_trials(list(range(4)), WorkerSpec(Scratch, (str(tmp_path), (1,))), LocalBackend(2), progress=False)
    left = [Path(f) for f in run.results] + [Path((tmp_path / "killed_1").read_text())]
    assert run.retries >= 1 and len(left) == 5
    assert all(p.parent != Path(tempfile.gettempdir()) for p in left)  # in the pool's own scratch folder
    assert not any(p.exists() or p.parent.exists() for p in left)  # removed, the killed worker's too


def test_ctrl_c_stops_the_workers_and_keeps_what_finished():
    def interrupt_after_two(item, result):
        if item == 1:
            raise KeyboardInterrupt
        return result

    with pytest.raises(TrialsInterrupted) as e:
        run_trials([0, 1, 2, 3, 4, 5], WorkerSpec(Square), LocalBackend(2), progress=False,
                   on_result=interrupt_after_two)
    assert isinstance(e.value, KeyboardInterrupt)
    assert 1 not in e.value.finished and all(v[0] == k for k, v in e.value.finished.items())
    assert mp.active_children() == []  # no worker process left running


def test_make_backend_refuses_bad_choices():
    with pytest.raises(ConfigError, match="local, ray"):
        make_backend("dask")
    with pytest.raises(ConfigError, match="needs backend 'ray'"):
        make_backend("local", 2, ray_address="auto")
    with pytest.raises(ConfigError, match=">= 1"):
        make_backend("local", 0)


def test_pack_unpack_dir_round_trip(tmp_path):
    src = tmp_path / "ckpt"
    (src / "sub").mkdir(parents=True)
    (src / "model.safetensors").write_bytes(os.urandom(1000))
    (src / "sub" / "config.json").write_text("{}")
    out = unpack_dir(pack_dir(src), tmp_path / "copy")
    assert (out / "model.safetensors").read_bytes() == (src / "model.safetensors").read_bytes()
    assert (out / "sub" / "config.json").read_text() == "{}"
    with pytest.raises(ConfigError, match="not a directory"):
        pack_dir(tmp_path / "missing")


def test_local_path_never_imports_ray(tmp_path):
    """Every verb registered, a local two-process fan-out run: neither the driver nor a worker imports ray."""
    script = tmp_path / "probe.py"
    script.write_text(textwrap.dedent("""
        import sys

        class Probe:
            def run(self, item):
                return "ray" in sys.modules

        if __name__ == "__main__":
            import teleskill.cli  # noqa: F401  (registers every verb)
            import teleskill.evaluation.experiments  # noqa: F401
            import teleskill.operator.collect  # noqa: F401
            from teleskill.parallel import WorkerSpec, make_backend, run_trials

            run = run_trials([0, 1, 2], WorkerSpec(Probe), make_backend("local", 2), progress=False)
            print("driver", "ray" in sys.modules, "workers", any(run.results))
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split() == ["driver", "False", "workers", "False"], out.stderr


class InterruptAfterFirst(LocalBackend):
    """In-process backend that delivers one result, then behaves as if Ctrl-C was pressed."""

    def __init__(self) -> None:
        super().__init__(1)

    def map(self, spec, items):
        stream = super().map(spec, items)
        yield next(stream)
        stream.close()
        raise KeyboardInterrupt


def test_eval_interrupted_keeps_the_finished_trials(tmp_path):
    import json

    import numpy as np
    import torch

    from teleskill.evaluation.harness import EvalConfig, evaluate
    from teleskill.skills.checkpoint import save_checkpoint
    from teleskill.skills.config import HSNConfig
    from teleskill.skills.hsn import HSN

    torch.manual_seed(0)
    model = HSN(HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                          decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16))
    std = np.ones(9)
    std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
    ckpt = str(save_checkpoint(tmp_path / "tiny", model.eval()))
    cfg = EvalConfig(policy=ckpt, task="pick_place", trials=3, max_duration_s=0.2, record_size=(32, 32),
                     progress=False)
    with pytest.raises(TrialsInterrupted):
        evaluate(cfg, tmp_path / "out", backend=InterruptAfterFirst())
    partial = json.loads((tmp_path / "out" / "results.partial.json").read_text())
    assert partial["interrupted"] is True and [t["seed"] for t in partial["trials"]] == [0]
    assert not (tmp_path / "out" / "results.json").exists()
