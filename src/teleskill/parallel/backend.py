"""The one place that turns a backend name into a :class:`Backend`."""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, Protocol

from teleskill.errors import ConfigError
from teleskill.parallel.spec import WorkerSpec

#: backend names accepted by :func:`make_backend` (and ``--backend``).
BACKENDS = ("local", "ray")
#: how a Ray backend makes ``WorkerSpec.dirs`` visible to the workers.
DIRS_VIA = ("object_store", "shared")
#: ``--backend`` / ``--ray-address`` help texts, the same on every verb that fans out rollouts.
BACKEND_HELP = "Where workers run: local (processes on this machine) or ray (a Ray runtime or cluster; pip install -e '.[cluster]')."
RAY_ADDRESS_HELP = "With --backend ray: 'auto' joins a running cluster (ray start / Slurm / KubeRay); empty starts a local Ray runtime."


class Backend(Protocol):
    """Runs the items of one :class:`WorkerSpec` on its workers.

    Attributes:
        name: ``local`` or ``ray``.
        workers: worker processes (actors) it runs at once.
        retries: items re-run so far because their worker died (killed process, lost node).
    """

    name: str
    workers: int
    retries: int

    def map(self, spec: WorkerSpec, items: list[Any]) -> Generator[tuple[int, Any], None, None]:
        """Yield ``(position in items, result)`` as items finish, each position exactly once.

        Closing the iterator early (an exception or Ctrl-C in the caller) stops the workers.
        """
        ...


def make_backend(name: str = "local", workers: int = 2, ray_address: str = "",
                 dirs_via: str = "object_store") -> Backend:
    """A backend by name.

    Args:
        name: ``local`` (process pool on this machine; in-process for one worker) or ``ray``.
        workers: worker processes (``ray``: actors of one CPU each).
        ray_address: ``ray`` only: ``auto`` joins a running cluster, ``ray://host:10001`` a remote one,
            empty starts a local Ray runtime with ``workers`` CPUs (reused when one is already running).
        dirs_via: ``ray`` only: ``object_store`` ships the worker directories (checkpoints) through Ray's
            object store; ``shared`` passes their paths, which must exist on every node (shared storage).

    Raises:
        ConfigError: an unknown name or option, fewer than one worker, or ``ray`` without Ray installed.
    """
    if name not in BACKENDS:
        raise ConfigError(f"backend {name!r} is unknown; use one of {', '.join(BACKENDS)}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if name == "local":
        if ray_address:
            raise ConfigError(f"ray_address {ray_address!r} needs backend 'ray' (the local backend uses no cluster)")
        from teleskill.parallel.local import LocalBackend

        return LocalBackend(workers)
    if dirs_via not in DIRS_VIA:
        raise ConfigError(f"checkpoint transfer {dirs_via!r} is unknown; use one of {', '.join(DIRS_VIA)}")
    from teleskill.parallel.ray_backend import RayBackend

    return RayBackend(workers, ray_address, dirs_via)
