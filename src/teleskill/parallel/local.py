"""The local backend: worker processes on this machine (``multiprocessing`` *spawn*), or the calling
process itself for one worker or one item.

Each process builds its worker once (the pool's initializer) and runs whole items. A worker process
that dies (killed, out of memory) breaks the pool: a new pool re-runs the items that had not finished,
each at most ``WorkerSpec.max_retries`` times, and :attr:`LocalBackend.retries` counts them. Workers
ignore SIGINT, so Ctrl-C reaches only the caller, which terminates them.

Every pool's processes make their temporary files in one scratch folder the caller owns
(``tempfile.tempdir`` in the worker), removed when the pool is done: a worker killed mid-item cannot clean up
after itself, and its half-written scratch repository must not outlive the run.
"""

from __future__ import annotations

import atexit
import multiprocessing as mp
import shutil
import signal
import tempfile
from collections.abc import Generator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from teleskill.errors import WorkerLostError
from teleskill.parallel.spec import WorkerSpec, close_worker, prepare_process

_WORKER: Any = None
_BUILD_ERROR: BaseException | None = None


def _init(spec: WorkerSpec, scratch: str) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    prepare_process()
    tempfile.tempdir = scratch  # the pool's scratch folder: removed by the caller, even after a kill
    global _WORKER, _BUILD_ERROR
    try:
        _WORKER = spec.build(*spec.args, **spec.dirs)
    except Exception as e:  # noqa: BLE001 - raised by the first item, so the caller sees the real error
        _BUILD_ERROR = e
        return
    # A pool process ends by returning from its loop (spawn children exit through sys.exit, so atexit
    # runs): the worker then closes its simulator and removes its scratch folders, as in-process ones do.
    atexit.register(close_worker, _WORKER)


def _run(item: Any) -> Any:
    if _BUILD_ERROR is not None:
        raise _BUILD_ERROR
    return _WORKER.run(item)


class LocalBackend:
    """Worker processes on this machine.

    Args:
        workers: processes; 1 runs the items in the calling process.
    """

    name = "local"

    def __init__(self, workers: int = 2) -> None:
        self.workers = int(workers)
        self.retries = 0

    def map(self, spec: WorkerSpec, items: list[Any]) -> Generator[tuple[int, Any], None, None]:
        if self.workers <= 1 or len(items) <= 1:
            yield from self._inline(spec, items)
        else:
            yield from self._pool(spec, items)

    def _inline(self, spec: WorkerSpec, items: list[Any]) -> Generator[tuple[int, Any], None, None]:
        worker = spec.build(*spec.args, **spec.dirs)
        try:
            for pos, item in enumerate(items):
                yield pos, worker.run(item)
        finally:
            close_worker(worker)

    def _pool(self, spec: WorkerSpec, items: list[Any]) -> Generator[tuple[int, Any], None, None]:
        scratch = tempfile.mkdtemp(prefix="teleskill-pool-")
        try:
            yield from self._rounds(spec, items, scratch)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)

    def _rounds(self, spec: WorkerSpec, items: list[Any], scratch: str) -> Generator[tuple[int, Any], None, None]:
        todo = list(range(len(items)))
        attempts = [0] * len(items)
        while todo:
            pool = ProcessPoolExecutor(min(self.workers, len(todo)), mp_context=mp.get_context("spawn"),
                                       initializer=_init, initargs=(spec, scratch))
            futures: dict[Future, int] = {pool.submit(_run, items[pos]): pos for pos in todo}
            todo = []
            try:
                while futures:
                    done, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for fut in done:
                        pos = futures.pop(fut)
                        try:
                            result = fut.result()
                        except BrokenProcessPool:
                            todo.append(pos)
                            continue
                        yield pos, result
            finally:
                if futures:  # left early (an error or Ctrl-C in the caller): stop the workers now
                    for proc in list(getattr(pool, "_processes", {}).values()):
                        proc.terminate()
                pool.shutdown(wait=True, cancel_futures=True)
            for pos in todo:
                attempts[pos] += 1
                if attempts[pos] > spec.max_retries:
                    raise WorkerLostError(f"item {items[pos]!r}: its worker process died {attempts[pos]} times; "
                                          "giving up (look for out-of-memory kills in `dmesg`)")
            self.retries += len(todo)
            todo.sort()
