"""A Dask cluster as a place to run a study's calls (`calibrate` and
`reproduce` with ``--scheduler``): dask.distributed is optional (the
``[dask]`` extra) and imported here alone, when a cluster is asked for."""

from __future__ import annotations

from typing import Iterable, Iterator

#: How long connecting to the scheduler may take.
CONNECT_TIMEOUT = "10s"


def on_cluster(scheduler: str, calls: Iterable[tuple]) -> Iterator[tuple]:
    """Run each call ``(fn, *args)`` on the Dask cluster whose scheduler is
    at `scheduler`; yield ``(call, result)`` as each finishes. ValueError,
    saying what to do, where dask.distributed is not installed or the
    scheduler cannot be reached."""
    try:
        import distributed  # lazy: an optional dependency (the [dask] extra), 0.3 s of CPU to load
    except ImportError:  # pragma: no cover
        raise ValueError("--scheduler needs dask.distributed; accepted: pip install 'pbd-vs-fem[dask]'") from None
    try:
        client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as e:
        raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r} ({e}); "
                         "accepted: a running scheduler's address") from None
    try:
        futures = {client.submit(call[0], *call[1:], pure=False): call for call in calls}
        for f in distributed.as_completed(futures):
            yield futures[f], f.result()
    finally:
        client.close()
