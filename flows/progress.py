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


COMPILING_NOTE = "compiling solver kernels, first run only (about a minute; `python -m tasks.warm` does it ahead)"


def solver_cache_cold() -> bool:
    """Whether numba's on-disk cache lacks the solver's kernel for this source (a fresh install
    or checkout, ``tasks/warm.py``): the first solve then compiles for about a minute. Reads
    numba's cache index of ``advance_serial`` (numba returns an empty index for a missing or
    stale cache); any doubt reads as warm, so the note never appears by mistake."""
    from tasks.solve import levelset  # numba: imported only when a command is about to solve

    try:
        return not levelset.advance_serial._cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 - numba internals moved: say nothing rather than guess
        return False


def note_if_compiling(stream=None) -> bool:
    """Print COMPILING_NOTE on stderr when :func:`solver_cache_cold`; returns whether it did."""
    if solver_cache_cold():
        print(COMPILING_NOTE, file=stream or sys.stderr, flush=True)
        return True
    return False
