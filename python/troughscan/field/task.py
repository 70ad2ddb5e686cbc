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
  collector is done and is not run again (:func:`is_done`);
- a collector's failure (a corrupt scan, a registration that does not converge) is caught and
  returned as its one-line error (:func:`troughscan.cli.describe_error`); the other collectors go on.
"""

from __future__ import annotations

import json
import os
import resource
import time
from pathlib import Path

from ..errors import FileFormatError
from ..io.run_folder import _jsonable, read_manifest, sha256_file, verify_outputs
from .spec import CollectorSpec, run_arguments

__all__ = ["COLLECTORS_DIR", "collector_folder", "collector_summary", "is_done", "run_collector"]

#: The subfolder of a field's output holding one results folder per collector.
COLLECTORS_DIR = "collectors"

#: Status of a collector in the field's results.
OK, NOT_CONVERGED, FAILED = "ok", "not converged", "failed"


def collector_folder(out, collector: CollectorSpec) -> Path:
    """The results folder of ``collector`` in the field output ``out`` (absolute)."""
    return Path(os.path.abspath(out)) / COLLECTORS_DIR / collector.id


def is_done(folder, args) -> bool:
    """True when ``folder`` holds a complete ``troughscan run`` of exactly these arguments on exactly
    these inputs: the manifest's version, command and options equal this run's, every input it
    lists has the SHA-256 recorded, and every output matches the manifest (nothing missing,
    changed or added)."""
    from .. import __version__  # (here: troughscan imports this package before it sets its version)
    from ..cli._options import parsed_options

    try:
        doc = read_manifest(folder)
    except FileFormatError:
        return False
    if doc.get("troughscan") != __version__ or doc.get("command") != "run":
        return False
    if doc["options"] != _jsonable(parsed_options(args)):
        return False
    for rec in doc["inputs"]:
        p = Path(rec.get("resolved", ""))
        if not p.is_file() or p.stat().st_size != rec.get("bytes") or sha256_file(p) != rec.get("sha256"):
            return False
    try:
        verify_outputs(folder)
    except FileFormatError:
        return False
    return True


def run_collector(collector: CollectorSpec, out: str) -> dict:
    """Run one collector into ``out/collectors/<id>`` unless it is done (:func:`is_done`); return its
    summary (:func:`collector_summary`, with ``skipped``, ``seconds``, the worker's ``pid`` and its
    peak resident memory ``peak_rss_bytes``). Never raises for a collector's own failure: the
    summary's ``status`` is ``failed`` and ``error`` its one line."""
    from ..cli import describe_error
    from ..cli import run as run_command

    t0 = time.perf_counter()
    folder = collector_folder(out, collector)
    args = run_arguments(collector, folder)
    skipped = is_done(folder, args)
    code, error = 0, None
    if not skipped:
        try:
            code = run_command.run(args)
        except Exception as exc:  # the collector's failure is its result; the field goes on
            code, error = 2, describe_error(exc, args)
    summary = {"id": collector.id, "position_m": collector.position_m, "folder": str(folder)}
    if error is not None:
        summary.update(status=FAILED, error=error)
    else:
        summary.update(collector_summary(folder))
        if not skipped and code != 0:
            summary["status"] = NOT_CONVERGED
    summary.update(
        skipped=skipped,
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
