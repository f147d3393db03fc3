"""The Ray backend: one actor per worker (one CPU each) on a local Ray runtime or a cluster.

An actor builds its worker once, as a pool initializer does, and runs one item per call; the driver
keeps every actor busy with one item at a time and collects results as they finish. Directories the
workers need (a checkpoint) go through Ray's object store by default: the driver packs each once, every
actor unpacks its copy into a private temporary folder, so nothing but the installed package has to
exist on the worker nodes; with ``dirs_via="shared"`` the driver's paths are passed as they are and
must exist on every node.

Faults: an actor that dies during an item (its process killed, its node lost) is replaced by a new
actor and the item re-run there, at most ``WorkerSpec.max_retries`` times; no result of a dead actor
is ever returned, so every item's result arrives exactly once. Errors raised by the worker code (not
deaths) reach the caller as they would locally. Leaving :meth:`RayBackend.map` early (an error or
Ctrl-C in the caller) kills the actors; a Ray runtime this backend started stays up for the process's
next call and stops when the process exits.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from collections import deque
from collections.abc import Generator
from pathlib import Path
from typing import Any

from teleskill.errors import ConfigError, WorkerLostError
from teleskill.parallel.spec import WorkerSpec, close_worker, prepare_process
from teleskill.parallel.transfer import pack_dir, unpack_dir

log = logging.getLogger(__name__)


def import_ray() -> Any:
    """The ``ray`` module, or a ConfigError saying how to install it."""
    try:
        import ray
    except ModuleNotFoundError as e:
        raise ConfigError("backend 'ray' needs Ray: pip install -e '.[cluster]' (or pip install 'ray==2.60.0'), "
                          "or use --backend local") from e
    return ray


class TrialActor:
    """The body of a Ray actor: builds one worker from a :class:`WorkerSpec` and runs items on it.

    Args:
        spec: the worker to build (``spec.dirs`` is ignored: ``shipped`` replaces it).
        shipped: keyword -> the object-store reference of a :func:`pack_dir` archive, or a path (shared storage).
        scratch_root: the driver's scratch folder for this run; where it exists (an actor on the driver's node)
            the actor's own folder is made inside it, so the driver removes it even after the actor was killed.
            Every temporary file of the worker goes in the actor's folder (``tempfile.tempdir``).
    """

    def __init__(self, spec: WorkerSpec, shipped: dict[str, Any], scratch_root: str = "") -> None:
        import ray

        prepare_process()
        root = scratch_root if scratch_root and Path(scratch_root).is_dir() else None
        self._tmp = tempfile.mkdtemp(prefix="teleskill-worker-", dir=root)
        tempfile.tempdir = self._tmp  # the worker's scratch repositories too: close() or the driver removes them
        self._worker: Any = None
        self._error: Exception | None = None
        try:
            dirs = {k: self._visible(k, v) if isinstance(v, str) else str(unpack_dir(ray.get(v), Path(self._tmp) / k))
                    for k, v in shipped.items()}
            self._worker = spec.build(*spec.args, **dirs)
        except Exception as e:  # noqa: BLE001 - raised by run(), so the driver sees the real error, not a death
            self._error = e

    @staticmethod
    def _visible(key: str, path: str) -> str:
        if not Path(path).is_dir():
            import socket

            raise ConfigError(f"{key} directory {path} does not exist on worker node {socket.gethostname()}; "
                              "put it on storage every node mounts, or ship it with checkpoint_via=object_store")
        return path

    def run(self, item: Any) -> Any:
        if self._error is not None:
            raise self._error
        return self._worker.run(item)

    def close(self) -> None:
        if self._worker is not None:
            close_worker(self._worker)
        shutil.rmtree(self._tmp, ignore_errors=True)


class RayBackend:
    """Ray actors, one CPU each.

    Args:
        workers: actors running at once.
        address: ``auto`` joins a running cluster, ``ray://host:10001`` a remote one; empty starts a local
            runtime with ``workers`` CPUs unless this process already has one.
        dirs_via: ``object_store`` or ``shared`` (see the module docstring).
    """

    name = "ray"

    def __init__(self, workers: int = 2, address: str = "", dirs_via: str = "object_store") -> None:
        self.workers = int(workers)
        self.address = address
        self.dirs_via = dirs_via
        self.retries = 0
        self.ray = import_ray()

    def _init(self) -> None:
        ray = self.ray
        if ray.is_initialized():
            return
        if self.address:
            try:
                ray.init(address=self.address, logging_level=logging.WARNING)
            except (ConnectionError, TimeoutError, RuntimeError) as e:
                raise ConfigError(f"cannot join the Ray cluster at {self.address!r} ({e}); is `ray start` running "
                                  "there, and is this command on one of its nodes?") from e
            return
        for attempt in range(2):  # Ray waits a fixed 30 s for its raylet, which a loaded machine can miss once
            try:
                ray.init(num_cpus=self.workers, include_dashboard=False, logging_level=logging.WARNING)
                return
            except Exception as e:  # noqa: BLE001 - Ray raises a bare Exception on a startup timeout
                ray.shutdown()
                if attempt:
                    raise ConfigError(f"a local Ray runtime did not start ({e}); retry, or use --backend local") from e

    def _shipped(self, spec: WorkerSpec) -> dict[str, Any]:
        if self.dirs_via == "shared":
            return {k: str(Path(v).resolve()) for k, v in spec.dirs.items()}
        return {k: self.ray.put(pack_dir(v)) for k, v in spec.dirs.items()}

    def map(self, spec: WorkerSpec, items: list[Any]) -> Generator[tuple[int, Any], None, None]:
        ray = self.ray
        self._init()
        from ray.exceptions import ObjectLostError, RayActorError

        actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(TrialActor)
        shipped = self._shipped(spec)
        scratch_root = tempfile.mkdtemp(prefix="teleskill-ray-")  # actors on this node work inside it

        def start() -> Any:
            return actor_cls.remote(spec, shipped, scratch_root)

        cpus = int(ray.cluster_resources().get("CPU", self.workers))
        if cpus < self.workers:
            log.warning("ray: %d workers asked, the cluster has %d CPUs; running %d actors", self.workers, cpus, cpus)
        todo = deque(range(len(items)))
        attempts = [0] * len(items)
        actors = [start() for _ in range(max(1, min(self.workers, cpus, len(items))))]
        running: dict[Any, tuple[Any, int]] = {}  # result ref -> (actor, position)

        def submit(actor: Any) -> None:
            if todo:
                pos = todo.popleft()
                running[actor.run.remote(items[pos])] = (actor, pos)

        try:
            for actor in actors:
                submit(actor)
            while running:
                (ref,), _ = ray.wait(list(running), num_returns=1)
                actor, pos = running.pop(ref)
                try:
                    result = ray.get(ref)
                except (RayActorError, ObjectLostError) as e:
                    attempts[pos] += 1
                    if attempts[pos] > spec.max_retries:
                        raise WorkerLostError(f"item {items[pos]!r}: its Ray worker died {attempts[pos]} times; "
                                              f"giving up ({e})") from e
                    self.retries += 1
                    log.warning("ray worker died running item %r (%s); re-running it on a new worker",
                                items[pos], type(e).__name__)
                    ray.kill(actor)
                    actors[actors.index(actor)] = actor = start()
                    todo.appendleft(pos)
                    submit(actor)
                    continue
                yield pos, result
                submit(actor)
        finally:
            for actor in actors:
                try:
                    if not running:
                        ray.get(actor.close.remote(), timeout=10)
                except Exception:  # noqa: BLE001 - a dead or stuck actor is killed below anyway
                    pass
                ray.kill(actor)
            shutil.rmtree(scratch_root, ignore_errors=True)  # what killed actors on this node left behind
