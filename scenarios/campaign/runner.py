"""The loop every campaign command shares: dispatch the runs still to do, store each result as it
comes back, tell the caller, show progress — and on an interruption (Ctrl-C, SIGTERM) stop the
workers at once, leaving the finished runs on disk for ``--resume``."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from scenarios.campaign.dispatch import dispatch_runs
from scenarios.campaign.plan import RunSpec
from scenarios.campaign.run import ControllerFactory
from scenarios.campaign.store import store_run

__all__ = ["run_campaign"]


def run_campaign(
    todo: Sequence[RunSpec],
    runs_dir: Path,
    *,
    backend: str = "local",
    workers: int = 1,
    scheduler: str | None = None,
    factory: ControllerFactory | None = None,
    post: Callable[[Any], Mapping[str, Any]] | None = None,
    keep: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
    on_result: Callable[[dict[str, Any]], str] | None = None,
    progress: bool = False,
    total: int = 0,
    skipped: int = 0,
    desc: str = "runs",
) -> int:
    """Run ``todo`` and store each result under ``runs_dir``; returns the number of runs done.

    ``keep`` maps a result to what is stored (default: all of it); ``on_result`` is called with the
    stored result after it is written and returns the progress bar's text. ``progress``: a tqdm bar
    (stderr) of ``total`` runs, ``skipped`` of them done already. The other options are
    :func:`scenarios.campaign.dispatch.dispatch_runs`'s.
    """
    bar = None
    if progress:
        from tqdm import tqdm  # only for an interactive run

        bar = tqdm(total=total, initial=skipped, desc=desc, unit="run", dynamic_ncols=True)
    ran = 0
    results = dispatch_runs(
        todo, backend=backend, workers=workers, scheduler=scheduler, factory=factory, post=post
    )
    try:
        for result in results:
            stored = keep(result) if keep is not None else result
            store_run(runs_dir, stored)
            ran += 1
            text = on_result(stored) if on_result is not None else ""
            if bar is not None:
                bar.set_postfix_str(text)
                bar.update(1)
    finally:
        results.close()  # an interrupted campaign stops its workers now; finished runs are on disk
        if bar is not None:
            bar.close()
    return ran
