"""One collector of a field, as one task: ``troughscan run`` into the collector's own folder.

The task runs on a Dask worker (or in a plain loop); it reads the scans from their paths itself and
returns a small summary dict, so that no point cloud ever passes through the scheduler. It is
idempotent, which is what makes a field resumable and a retried task harmless:

- the collector's folder is written by ``run`` as one unit (``.<id>.partial-<pid>`` beside it,
  renamed into place with ``manifest.json`` last; :class:`~troughscan.io.run_folder.RunFolder`), so a
  worker killed mid-task leaves no half-written folder — its ``.partial`` is removed by the next run
  into that folder, which holds the folder's lock;
- before running, the task reads the folder's manifest: when it lists the same troughscan version,
  the same options, inputs whose SHA-256 still match, and outputs that all match their SHA-256, the
  collector is done and is not run again (:func:`is_done`). A file is hashed again only when its size
  or modification time differs from those recorded when it was last hashed, in
  ``collectors/.<id>.stat.json`` beside the folder (:func:`record_stat`; tied to the folder by its
  manifest's SHA-256), or always with ``verify=True`` (``troughscan field --verify-inputs``): a 1/4
  collector holds 11 GB of scans. As git does, a file modified less than :data:`RACY_SECONDS` before
  it was recorded is hashed anyway (a change within the file system's time resolution keeps its
  modification time);
- a collector's failure (a corrupt scan, a registration that does not converge) is caught and
  returned as its one-line error (:func:`troughscan.cli.describe_error`); the other collectors go on.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import time
from pathlib import Path

from ..errors import FileFormatError
from ..io._atomic import write_text_atomic
from ..io.run_folder import (
    MANIFEST,
    file_reading,
    jsonable,
    read_manifest,
    sha256_file,
    verify_inputs,
    verify_outputs,
)
from .spec import CollectorSpec, run_arguments

__all__ = [
    "COLLECTORS_DIR",
    "RACY_SECONDS",
    "collector_folder",
    "collector_summary",
    "is_done",
    "record_stat",
    "run_collector",
    "stat_path",
]

#: The subfolder of a field's output holding one results folder per collector.
COLLECTORS_DIR = "collectors"

#: ``.<id>.stat.json``'s ``format`` value.
STAT_FORMAT = "troughscan-field-stat/1"

#: A file whose modification time is less than this before it was recorded (s) is hashed again at
#: the next check: a change written within the file system's time resolution would keep its time.
RACY_SECONDS = 2.0

#: Status of a collector in the field's results.
OK, NOT_CONVERGED, FAILED = "ok", "not converged", "failed"


def collector_folder(out, collector: CollectorSpec) -> Path:
    """The results folder of ``collector`` in the field output ``out`` (absolute)."""
    return Path(os.path.abspath(out)) / COLLECTORS_DIR / collector.id


def stat_path(folder) -> Path:
    """The file recording the sizes and modification times of ``folder``'s inputs and outputs as
    they were when last hashed: ``.<id>.stat.json`` beside it."""
    folder = Path(folder)
    return folder.parent / f".{folder.name}.stat.json"


def _read_stat(folder: Path) -> dict:
    """``{("input", resolved) | ("output", relative): [bytes, mtime_ns, sha256]}`` of the entries of
    ``.<id>.stat.json`` that may be trusted: it belongs to this very folder (the manifest's SHA-256),
    and each entry's file was modified at least :data:`RACY_SECONDS` before it was recorded."""
    try:
        doc = json.loads(stat_path(folder).read_text(encoding="utf-8"))
        if doc.get("format") != STAT_FORMAT or doc.get("manifest_sha256") != sha256_file(folder / MANIFEST):
            return {}
        out = {}
        for kind in ("input", "output"):
            for key, (size, mtime, digest, recorded) in doc[kind + "s"].items():
                if mtime <= recorded - RACY_SECONDS * 1e9:
                    out[(kind, key)] = [size, mtime, digest]
        return out
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def record_stat(folder, stats: dict) -> None:
    """Write ``.<id>.stat.json`` for ``folder``: ``stats`` maps ``("input", resolved)`` or
    ``("output", relative)`` to ``[bytes, mtime_ns, sha256, recorded_ns]``, each the file's size and
    modification time read *before* the content with that SHA-256 was hashed (or written) and the
    time of that reading."""
    folder = Path(folder)
    doc = {"format": STAT_FORMAT, "manifest_sha256": sha256_file(folder / MANIFEST), "inputs": {}, "outputs": {}}
    for (kind, key), entry in sorted(stats.items()):
        doc[kind + "s"][key] = entry
    write_text_atomic(stat_path(folder), json.dumps(doc, indent=0) + "\n")


def is_done(folder, args, *, verify: bool = False) -> bool:
    """True when ``folder`` holds a complete ``troughscan run`` of exactly these arguments on exactly
    these inputs: the manifest's version, command and options equal this run's, every input it
    lists has the SHA-256 recorded, and every output matches the manifest (nothing missing,
    changed or added).

    A file whose size and modification time are those recorded in ``.<id>.stat.json`` when it was
    last hashed is not hashed again, unless ``verify``; when the collector is done and a file had to
    be hashed, that record is brought up to date (:func:`record_stat`)."""
    from .. import __version__  # (here: troughscan imports this package before it sets its version)
    from ..cli._options import parsed_options

    folder = Path(folder)
    try:
        doc = read_manifest(folder)
    except FileFormatError:
        return False
    if doc.get("troughscan") != __version__ or doc.get("command") != "run":
        return False
    if doc["options"] != jsonable(parsed_options(args)):
        return False
    trusted = {} if verify else _read_stat(folder)
    inputs, outputs = {}, {}
    try:
        verify_inputs(doc, trusted={k: v for (kind, k), v in trusted.items() if kind == "input"}, readings=inputs)
        verify_outputs(folder, trusted={k: v for (kind, k), v in trusted.items() if kind == "output"}, readings=outputs)
    except FileFormatError:
        return False
    readings = {("input", k): v for k, v in inputs.items()} | {("output", k): v for k, v in outputs.items()}
    if any(r["hashed"] for r in readings.values()):
        with contextlib.suppress(OSError):
            record_stat(folder, {key: r["reading"] for key, r in readings.items()})
    return True


def _record_after_run(folder: Path, before: dict, t_before: int) -> None:
    """The stat record of a run just written: each input as read before the run (``before``, at
    ``t_before``) when it is unchanged since, with the SHA-256 the manifest gives it (hashed as the
    run ended); each output with the manifest's SHA-256, as of the manifest's writing."""
    doc = read_manifest(folder)
    written = (folder / MANIFEST).stat().st_mtime_ns
    stats = {}
    for rec in doc["inputs"]:
        key = ("input", rec["resolved"])
        with contextlib.suppress(OSError):
            if key[1] in before and file_reading(key[1]) == before[key[1]]:
                stats[key] = [*before[key[1]], rec["sha256"], t_before]
    for rec in doc["outputs"]:
        with contextlib.suppress(OSError):
            stats[("output", rec["path"])] = [*file_reading(folder / rec["path"]), rec["sha256"], written]
    record_stat(folder, stats)


def run_collector(collector: CollectorSpec, out: str, *, verify: bool = False) -> dict:
    """Run one collector into ``out/collectors/<id>`` unless it is done (:func:`is_done`, which
    hashes every file again when ``verify``); return its summary (:func:`collector_summary`, with
    ``skipped``, ``started`` (Unix time, s), ``seconds``, the worker's ``pid`` and its peak resident
    memory ``peak_rss_bytes``). Never raises for a collector's own failure: the summary's ``status``
    is ``failed`` and ``error`` its one line."""
    from ..cli import describe_error
    from ..cli import run as run_command

    t0, started = time.perf_counter(), time.time()
    folder = collector_folder(out, collector)
    args = run_arguments(collector, folder)
    skipped = is_done(folder, args, verify=verify)
    code, error = 0, None
    if not skipped:
        t_before, before = time.time_ns(), {}
        for f in collector.input_files():
            with contextlib.suppress(OSError):
                before[str(Path(f).resolve())] = file_reading(f)
        try:
            code = run_command.run(args)
        except Exception as exc:  # the collector's failure is its result; the field goes on
            code, error = 2, describe_error(exc, args)
        if error is None:
            with contextlib.suppress(OSError, FileFormatError):
                _record_after_run(folder, before, t_before)
    summary = {"id": collector.id, "position_m": collector.position_m, "folder": str(folder)}
    if error is not None:
        summary.update(status=FAILED, error=error)
    else:
        summary.update(collector_summary(folder))
        if not skipped and code != 0:
            summary["status"] = NOT_CONVERGED
    summary.update(
        skipped=skipped,
        started=started,
        seconds=time.perf_counter() - t0,
        pid=os.getpid(),
        peak_rss_bytes=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        argv=["troughscan", *args._argv],
    )
    return summary


def collector_summary(folder) -> dict:
    """The headline numbers of a finished ``run`` folder, from its manifests: intercept factor γ with
    its measurement σ, the design's, the optical loss Δγ = γ_design − γ, the RMS slope deviations
    SDx/SDy (mrad), the deviation from the reference (mm), Δx per strip and its mean (mm), the
    registration's uncertainty (mm), the verdict, the Monte-Carlo standard error of Δγ; ``status``
    ``ok`` or ``not converged`` (the registration, the best-fit or a strip fit did not)."""
    folder = Path(folder)
    top = read_manifest(folder)["results"]
    reg = read_manifest(folder / "registration")["results"]
    ins = read_manifest(folder / "inspection")["results"]
    foc = read_manifest(folder / "focus")["results"]
    surf = read_manifest(folder / "surface")["results"]
    opt = read_manifest(folder / "optics")["results"]
    optics_doc = json.loads((folder / "optics" / "optics.json").read_text(encoding="utf-8"))
    dx = [v for v in top.get("delta_x_mm", []) if v is not None]
    converged = (
        bool(reg.get("converged")) and bool(ins.get("converged")) and foc.get("strips_fitted") == foc.get("strips")
    )
    return {
        "status": OK if converged else NOT_CONVERGED,
        "intercept_factor": opt.get("intercept_factor"),
        "intercept_factor_sigma": opt.get("intercept_factor_sigma"),
        "intercept_factor_se": opt.get("intercept_factor_se"),
        "intercept_factor_design": opt.get("intercept_factor_design"),
        "optical_loss": opt.get("intercept_factor_loss"),
        "optical_loss_se": optics_doc.get("intercept_factor_loss_se"),
        "sdx_rms_mrad": surf.get("sdx_rms_mrad"),
        "sdy_rms_mrad": surf.get("sdy_rms_mrad"),
        "mean_deviation_mm": top.get("mean_deviation_mm"),
        "rms_deviation_mm": top.get("rms_deviation_mm"),
        "delta_x_mm": dx,
        "mean_delta_x_mm": sum(dx) / len(dx) if dx else None,
        "uncertainty_mm": top.get("uncertainty_mm"),
        "verdict": top.get("verdict"),
        "report": str(folder / "report.html"),
    }
