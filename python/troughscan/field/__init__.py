"""A whole solar field: many collectors, each taken through ``troughscan run`` as one Dask task,
resumable, ranked in one report.

:func:`run_field` is the stage's orchestrator: read the field (:mod:`.spec`), check the output
folder, start the cluster (:mod:`.cluster`), submit one task per collector (:mod:`.task`: the
collector's own ``troughscan run`` into ``OUT/collectors/<id>/``, skipped when already done),
gather the summaries as they come, rank them and write ``field.json``, ``field.csv``
(:mod:`.results`) and ``field.html`` (:mod:`.report`). :mod:`.simulate` writes a simulated field
with its truth.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from pathlib import Path

from ..errors import InputError
from .results import FieldResult
from .spec import CollectorSpec, FieldSpec, load_field
from .task import COLLECTORS_DIR, FAILED, run_collector

__all__ = ["CollectorSpec", "FieldResult", "FieldSpec", "check_field_output", "load_field", "run_field"]


def check_field_output(spec: FieldSpec, out) -> Path:
    """Refuse, before any work, an output folder that is an input or holds one (the field file,
    a scan, a reference), that is a file, or that holds files other than an earlier field run's."""
    out_p = Path(out)
    target = Path(os.path.realpath(out_p))
    if out_p.exists() and not out_p.is_dir():
        raise InputError("out", f"{out} is an existing file, not a folder; choose another --out")
    for f in [spec.source, *spec.input_files()]:
        r = Path(os.path.realpath(f))
        if r == target or target in r.parents:
            raise InputError("out", f"{out} holds the input {f}; choose another --out")
    if out_p.is_dir():
        ours = {"field.json", "field.csv", "field.html", COLLECTORS_DIR}
        foreign = sorted(p.name for p in out_p.iterdir() if p.name not in ours and not p.name.startswith("."))
        if foreign:
            raise InputError(
                "out", f"{out} holds {len(foreign)} file(s) that are not a troughscan field run (e.g. {foreign[0]})"
            )
    return out_p


def run_field(
    field,
    out,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    threads: int | None = None,
    memory_limit=None,
    verify_inputs: bool = False,
    progress: bool = False,
    client=None,
) -> FieldResult:
    """Run every collector of ``field`` (a :class:`FieldSpec` or a path for :func:`load_field`) into
    ``out`` on Dask and write the field's results; returns them.

    Parameters
    ----------
    field : FieldSpec or path
    out : path
        The field's folder: ``collectors/<id>/`` (each a ``troughscan run`` folder), ``field.json``,
        ``field.csv``, ``field.html``. A re-run into it skips the collectors already done on the
        same inputs and options, and re-runs the others.
    scheduler : str, optional
        A running Dask scheduler's address; default a local cluster (:func:`.cluster.field_client`).
    workers : int, optional
        Worker processes of the local cluster (default: the usable cores).
    threads : int, optional
        Native (Rust, BLAS) threads of each local worker (default: cores // workers).
    memory_limit : str, optional
        Per worker (e.g. ``"6GB"``).
    verify_inputs : bool
        Hash every file of a collector already done again (its inputs and results) instead of trusting
        those whose size and modification time are unchanged since they were last hashed.
    progress : bool
        A progress bar of the collectors on stderr.
    client : distributed.Client, optional
        An existing client to submit to (then ``scheduler``/``workers``/``threads``/``memory_limit``
        are unused).

    On Ctrl-C the client and the local cluster are closed (their worker processes ended), the
    unfinished collectors' temporary folders removed, and ``KeyboardInterrupt`` raised again: only
    complete collector folders remain.
    """
    from .cluster import field_client
    from .report import write_field_report

    spec = field if isinstance(field, FieldSpec) else load_field(field)
    out_p = check_field_output(spec, out)
    (out_p / COLLECTORS_DIR).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        if client is not None:
            summaries, n = _gather(client, spec, out_p, progress, verify_inputs), _worker_count(client)
        else:
            with field_client(scheduler, workers=workers, threads=threads, memory_limit=memory_limit) as c:
                summaries, n = _gather(c, spec, out_p, progress, verify_inputs), _worker_count(c)
    except KeyboardInterrupt:
        if scheduler is None:
            _remove_partials(out_p / COLLECTORS_DIR)
        raise
    result = FieldResult(spec.name, summaries, workers=n, seconds=time.perf_counter() - t0)
    result.meta = {"field": str(spec.source), "out": str(out_p)}
    result.write(out_p)
    write_field_report(result, out_p / "field.html")
    return result


def _worker_count(client) -> int:
    return len(client.scheduler_info().get("workers", {}))


def _gather(client, spec: FieldSpec, out: Path, progress: bool, verify: bool = False) -> list:
    """Submit one task per collector; the summaries as they complete. A task whose workers died
    more often than the scheduler allows is the collector's failure."""
    from distributed import as_completed

    from ..progress import progress_bar

    futures = {
        client.submit(run_collector, c, str(out), verify=verify, key=f"collector-{c.id}", pure=False): c
        for c in spec.collectors
    }
    summaries = []
    try:
        with progress_bar(len(futures), "collectors", progress, unit="collector") as bar:
            for fut in as_completed(futures):
                c = futures[fut]
                try:
                    summaries.append(fut.result())
                except Exception as exc:  # the task itself catches a collector's errors: this is its workers'
                    summaries.append(
                        {"id": c.id, "position_m": c.position_m, "status": FAILED, "error": _worker_error(exc)}
                    )
                bar(len(summaries), len(futures))
    finally:
        for fut in futures:
            fut.release()
    return summaries


def _worker_error(exc: BaseException) -> str:
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        return "its worker process died every time it ran (out of memory? raise --memory-limit, or fewer --workers)"
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def _remove_partials(folder: Path) -> None:
    """Remove the ``.<id>.partial-<pid>`` folders of tasks that were running when the field was
    stopped (their worker processes are gone)."""
    for p in folder.glob(".*.partial-*"):
        pid = p.name.rsplit("-", 1)[-1]
        alive = False
        with contextlib.suppress(ValueError, ProcessLookupError, PermissionError):
            os.kill(int(pid), 0)
            alive = True
        if not alive:
            shutil.rmtree(p, ignore_errors=True)
