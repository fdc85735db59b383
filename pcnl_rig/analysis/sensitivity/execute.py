"""Chunked execution of a sample design, locally or on a Dask cluster, with the same results either way.

The design is split into contiguous chunks of rows; each chunk is one call of :func:`run_chunk`, a top-level (and so
picklable) function of plain data: the scenario settings, the base parameters and the chunk's override arrays.  The
chunk results are put back in row order, so neither the chunk size nor where or in which order the chunks ran can
change the outcome.
"""

from __future__ import annotations

import functools
import os
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from pcnl_rig.analysis.sensitivity.scenarios import field_overrides, run_scenario, select_outputs
from pcnl_rig.analysis.sensitivity.spec import StudySpec, param_name
from pcnl_rig.errors import RigConnectionError, RigError

if TYPE_CHECKING:
    from distributed import Client

#: Called after each finished chunk with (rows done, rows in total).
ProgressCallback = Callable[[int, int], None]

#: How long to wait for a scheduler to answer before giving up (seconds).
CONNECT_TIMEOUT_S = 20.0


def run_chunk(spec: StudySpec, base: Any, columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Run one chunk of samples; the unit of work sent to a worker.

    :param spec: the study (scenario, parameters, outputs).
    :param base: the base model parameters (``None`` for the synthetic scenario).
    :param columns: parameter name → sampled values, all of the chunk's length.
    :returns: output name → float array of the chunk's length.
    """
    size = len(next(iter(columns.values())))
    overrides = field_overrides(spec.parameters, base, columns)
    return select_outputs(run_scenario(spec.scenario, base, overrides), spec.outputs, size)


def chunk_bounds(n: int, chunk_size: int) -> list[tuple[int, int]]:
    """Half-open row ranges ``[start, stop)`` covering ``n`` rows in chunks of at most ``chunk_size``."""
    return [(start, min(start + chunk_size, n)) for start in range(0, n, chunk_size)]


def _columns(spec: StudySpec, design: pd.DataFrame, start: int, stop: int) -> dict[str, np.ndarray]:
    names = [param_name(p) for p in spec.parameters]
    return {n: design[n].to_numpy(dtype=float)[start:stop].copy() for n in names}


def _assemble(spec: StudySpec, parts: dict[int, dict[str, np.ndarray]], index: pd.Index) -> pd.DataFrame:
    ordered = [parts[i] for i in sorted(parts)]
    data = {o: np.concatenate([part[o] for part in ordered]) for o in spec.outputs}
    return pd.DataFrame(data, index=index)


def execute(spec: StudySpec, design: pd.DataFrame, base: Any, *, chunk_size: int | None = None,
            client: Client | None = None, on_progress: ProgressCallback | None = None) -> pd.DataFrame:
    """Run every row of ``design`` through the study's scenario.

    :param design: one column per parameter name (as from :func:`draw_samples`).
    :param base: the base model parameters (from :func:`resolve_base`).
    :param chunk_size: rows per chunk; default the spec's ``chunk_size``.
    :param client: a connected Dask client to run the chunks on; ``None`` runs them here, one after another.
    :param on_progress: called after each chunk with (rows done, rows in total).
    :returns: one column per output, index aligned with ``design``.
    :raises RigError: if a chunk fails (the message names the chunk and its rows).
    """
    bounds = chunk_bounds(len(design), chunk_size or spec.chunk_size)
    total = len(design)
    parts: dict[int, dict[str, np.ndarray]] = {}
    done = 0
    if client is None:
        for i, (start, stop) in enumerate(bounds):
            call = functools.partial(run_chunk, spec, base, _columns(spec, design, start, stop))
            parts[i] = _guarded(i, start, stop, call)
            done += stop - start
            if on_progress:
                on_progress(done, total)
        return _assemble(spec, parts, design.index)
    from distributed import as_completed

    # Send the base parameters once, not with every chunk.  hash=False gives each run its own key: with content
    # hashing, a second run scattering the same parameters can race the release of the first run's copy and lose it.
    base_future = client.scatter(base, broadcast=True, hash=False) if base is not None else None
    run_id = uuid.uuid4().hex[:12]
    futures = {}
    for i, (start, stop) in enumerate(bounds):
        fut = client.submit(run_chunk, spec, base_future, _columns(spec, design, start, stop),
                            key=f"pcnl-sweep-{spec.name}-{run_id}-{i}")
        futures[fut] = (i, start, stop)
    try:
        for fut in as_completed(list(futures)):
            i, start, stop = futures[fut]
            parts[i] = _guarded(i, start, stop, fut.result)
            done += stop - start
            if on_progress:
                on_progress(done, total)
    except BaseException:
        # A failed chunk or Ctrl-C: do not leave the rest of the sweep running on the cluster.
        client.cancel([*futures, *([base_future] if base_future is not None else [])])
        raise
    return _assemble(spec, parts, design.index)


def _guarded(i: int, start: int, stop: int, fn: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    try:
        return fn()
    except RigError:
        raise
    except Exception as err:
        raise RigError(f"chunk {i} (samples {start}–{stop - 1}) failed: {type(err).__name__}: {err}") from err


@contextmanager
def dask_client(address: str, *, timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Client]:
    """A Dask client connected to ``address`` (``tcp://host:port``), or to a fresh local cluster for ``"local"``.

    :raises RigConnectionError: naming the address if the scheduler cannot be reached.
    """
    from distributed import Client, LocalCluster

    if address == "local":
        with LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            yield client
        return
    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as err:
        raise RigConnectionError(f"cannot reach the Dask scheduler at {address} ({err}); check that "
                                 "'dask scheduler' is running there and the address and port are right") from err
    try:
        yield client
    finally:
        client.close()
