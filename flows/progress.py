"""Progress of long stages: a rich bar in the terminal and a Prefect progress artifact.

The bar appears only when stderr is a terminal (silent in tests and logs); the artifact is always
published so the Prefect UI shows how far a run is.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager


@contextmanager
def stage_progress(description: str, total: int, *, enabled: bool | None = None):
    """Yield an ``advance()`` callable; each call marks one unit of ``total`` done."""
    from prefect.artifacts import create_progress_artifact, update_progress_artifact

    show = sys.stderr.isatty() if enabled is None else enabled
    artifact_id = create_progress_artifact(progress=0.0, description=description)
    done = 0
    bar = None
    if show and total:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

        bar = Progress("[bold]{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                       transient=False)
        bar.start()
        bar_task = bar.add_task(description, total=total)

    def advance() -> None:
        nonlocal done
        done += 1
        if bar is not None:
            bar.advance(bar_task)
        if artifact_id is not None:
            update_progress_artifact(artifact_id, progress=100.0 * done / max(total, 1))

    try:
        yield advance
    finally:
        if bar is not None:
            bar.stop()
