"""Fan-out of seeded trials (collection episodes, evaluation trials, ...) over worker processes.

One call runs a list of work items and returns their results in input order::

    from teleskill.parallel import WorkerSpec, make_backend, run_trials

    spec = WorkerSpec(build=MyWorker, args=(config,), dirs={"policy": "/path/to/checkpoint"})
    run = run_trials(items, spec, make_backend("ray", workers=8, ray_address="auto"), desc="eval")
    run.results, run.retries

``spec.build(*args, **dirs)`` runs once per worker process and returns an object with ``run(item)``
(and optionally ``close()``); ``dirs`` names directories that exist on the driver (a checkpoint): the
backend makes each visible to the workers and passes the worker-side path under the same keyword.
Backends: :class:`LocalBackend` (today's process pool, or in-process for one worker) and
:class:`RayBackend` (actors on a local Ray runtime or a cluster; ``pip install -e '.[cluster]'``).
Only :mod:`teleskill.parallel.ray_backend` imports ray, and only when a Ray backend runs.
"""

from teleskill.parallel.backend import BACKENDS, Backend, make_backend
from teleskill.parallel.local import LocalBackend
from teleskill.parallel.run import TrialRun, TrialsInterrupted, run_trials
from teleskill.parallel.spec import Worker, WorkerSpec

__all__ = ["BACKENDS", "Backend", "LocalBackend", "TrialRun", "TrialsInterrupted", "Worker", "WorkerSpec",
           "make_backend", "run_trials"]
