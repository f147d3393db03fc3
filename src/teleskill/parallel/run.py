"""``run_trials``: one progress bar and one result list, whichever backend runs the items."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from teleskill.parallel.backend import Backend
from teleskill.parallel.spec import WorkerSpec


@dataclass
class TrialRun:
    """The results of one :func:`run_trials` call.

    Attributes:
        results: one per item, in the items' order.
        retries: items re-run because their worker process (or node) died.
        backend: the backend's name.
        workers: its worker count.
        wall_s: wall-clock time from the first worker start to the last result [s].
    """

    results: list[Any]
    retries: int
    backend: str
    workers: int
    wall_s: float


class TrialsInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_trials`: the workers were stopped.

    Attributes:
        finished: position in the items -> result, for the items that finished before the interrupt
            (``on_result`` already ran for each).
        retries: items re-run before the interrupt.
    """

    def __init__(self, finished: dict[int, Any], retries: int) -> None:
        super().__init__(f"interrupted after {len(finished)} finished item(s)")
        self.finished = finished
        self.retries = retries


def run_trials(
    items: list[Any],
    spec: WorkerSpec,
    backend: Backend | None = None,
    *,
    desc: str = "trials",
    unit: str = "trial",
    progress: bool = True,
    on_result: Callable[[Any, Any], Any] | None = None,
    postfix: Callable[[list[Any]], dict[str, Any]] | None = None,
) -> TrialRun:
    """Run every item of ``items`` once on ``backend``'s workers built from ``spec``.

    Args:
        items: picklable work items (seeds, trial indices, ...), each handed to ``worker.run(item)``.
        spec: how each worker process builds its worker.
        backend: a :class:`Backend` (default: ``make_backend()``, two local processes).
        desc: progress-bar label.
        unit: progress-bar unit.
        progress: show the progress bar (tqdm, on stderr).
        on_result: called in this process as each result arrives, ``on_result(item, result)``; its
            return value is what :attr:`TrialRun.results` keeps (e.g. write an episode, keep its summary).
        postfix: progress-bar postfix from the results so far (e.g. ``{"success": "3/4"}``).

    Returns:
        The :class:`TrialRun`.

    Raises:
        TrialsInterrupted: on Ctrl-C, after the workers were stopped; it holds what finished.
        WorkerLostError: an item's worker died more than ``spec.max_retries`` times.
    """
    from tqdm import tqdm

    if backend is None:
        from teleskill.parallel.backend import make_backend

        backend = make_backend()
    t0 = time.perf_counter()
    if not items:  # nothing to run: no worker is built
        return TrialRun([], 0, backend.name, backend.workers, 0.0)
    done: dict[int, Any] = {}
    bar = tqdm(total=len(items), desc=desc, unit=unit, disable=not progress)
    stream = backend.map(spec, list(items))
    try:
        for pos, result in stream:
            if pos in done:
                raise RuntimeError(f"backend {backend.name} returned item {items[pos]!r} twice")
            done[pos] = on_result(items[pos], result) if on_result is not None else result
            info = dict(postfix(list(done.values()))) if postfix is not None else {}
            if backend.retries:
                info["retries"] = backend.retries
            if info:
                bar.set_postfix(info)
            bar.update(1)
    except KeyboardInterrupt as e:
        stream.close()
        raise TrialsInterrupted(done, backend.retries) from e
    finally:
        stream.close()
        bar.close()
    return TrialRun([done[i] for i in range(len(items))], backend.retries, backend.name, backend.workers,
                    time.perf_counter() - t0)
