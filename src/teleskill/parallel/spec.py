"""What a worker process builds once and runs many times: :class:`WorkerSpec` and the :class:`Worker` protocol."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Worker(Protocol):
    """Built once per worker process; runs one work item per call."""

    def run(self, item: Any) -> Any:
        """Run ``item`` (e.g. a seed or a trial index) and return a picklable result."""
        ...


@dataclass(frozen=True)
class WorkerSpec:
    """How to build a worker in any process, on any node.

    Attributes:
        build: a module-level callable (picklable by reference); ``build(*args, **dirs)`` returns a
            :class:`Worker` (it may also have ``close()``, called when the backend is done with it).
        args: picklable positional arguments of ``build``.
        dirs: keyword -> directory on the driver the worker needs (e.g. ``{"policy": ckpt_dir}``); the
            backend passes each as the path where the worker can read it (the same path locally; a copy
            unpacked from Ray's object store, or the same path on shared storage, on a cluster).
        max_retries: how often one item may be re-run after its worker process died (0 = never).
    """

    build: Callable[..., Worker]
    args: tuple[Any, ...] = ()
    dirs: dict[str, str] = field(default_factory=dict)
    max_retries: int = 3


def prepare_process() -> None:
    """Environment of a worker process before it builds anything: headless MuJoCo rendering, one BLAS thread."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def close_worker(worker: Any) -> None:
    """Call ``worker.close()`` when it has one."""
    close = getattr(worker, "close", None)
    if callable(close):
        close()
