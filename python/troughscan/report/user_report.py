"""The user's report on a measured collector: one self-contained HTML page from the output folders
of ``troughscan register``, ``inspect`` and ``focus`` (or the stage folders of ``troughscan run``),
with a CSV of every table beside it.

What it holds, in order: the verdict against the tolerances (:mod:`troughscan.report.verdict`),
Table 3 with the residual histograms, Table 5 with the deviation maps, Table 6 with the strip fits,
the surface model (deviation, σ and slope-deviation maps, per-bay table; ``troughscan surface``),
the optics (intercept factor, loss against the design, acceptance, flux; ``troughscan optics``),
and the provenance of every stage folder (:mod:`troughscan.report.provenance`). The paper's
values appear only with ``compare_paper`` (the demo's report always shows them): beside a real
collector they are a distraction, not a reference.

Files: ``F.html`` and the folder ``F_tables/`` beside it (``F`` the page's name without ``.html``):
one ``<table id>.csv`` per table (:mod:`troughscan.report.tables`) and the folder's
``manifest.json`` (a :class:`~troughscan.io.run_folder.RunFolder` of command ``report``: the stage
files read, with SHA-256, the options, and the verdict in its ``results``). Each appears complete or
not at all (the page written atomically after its tables folder; an earlier report's tables folder
is replaced whole); neither may be an input, lie in a stage folder's files or inside a run folder
(:func:`~troughscan.io.run_folder.check_output_file`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import FileFormatError, InputError
from ..io.run_folder import RunFolder
from .config import Tolerances
from .html import (
    HtmlReport,
    add_focus_section,
    add_inspection_section,
    add_optics_section,
    add_registration_section,
    add_surface_section,
)
from .provenance import MANIFEST, add_provenance_section, stage_provenance
from .tables import write_tables_csv
from .verdict import Verdict, strip_rms_deviation_mm, verdict

__all__ = ["UserReport", "tables_folder", "write_user_report"]

#: Stage → (the JSON file its folder must hold, the keyword argument naming the folder).
STAGE_FILES = {
    "registration": ("registration.json", "registration_dir"),
    "inspection": ("inspection.json", "inspection_dir"),
    "focus": ("focus.json", "focus_dir"),
    "surface": ("surface.json", "surface_dir"),
    "optics": ("optics.json", "optics_dir"),
}


@dataclass(frozen=True)
class UserReport:
    """What :func:`write_user_report` wrote: the page, the CSV folder and each table's CSV
    (``{table id: path}``), and the verdict."""

    html: Path
    tables_dir: Path
    tables: dict
    verdict: Verdict


def tables_folder(html_path) -> Path:
    """The CSV folder of the report ``html_path``: ``F_tables`` beside ``F.html``."""
    p = Path(html_path)
    return p.with_name(p.stem + "_tables")


def _stage_json(stage: str, folder) -> dict:
    """The JSON document of a stage folder; :class:`InputError` naming the folder's argument when
    it is absent, :class:`FileFormatError` when it is not JSON."""
    name, argument = STAGE_FILES[stage]
    path = Path(folder) / name
    if not path.is_file():
        raise InputError(argument, f"{folder} has no {name}")
    if stage == "registration":
        from ..io.registration_files import read_registration_json

        return read_registration_json(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise FileFormatError(path, f"not valid JSON ({exc})") from None


def _check_outputs(html: Path, tables_dir: Path, folders: dict) -> None:
    """Refuse, before any work, a page or tables folder that is (or lies in) a stage folder, or a
    page that is an existing folder or lands in a run folder: the report never writes over its inputs."""
    from ..io.run_folder import check_output_file

    check_output_file(html, inputs=list(folders.values()))
    for stage, folder in folders.items():
        f = Path(folder).resolve()
        for out in (html.resolve(), tables_dir.resolve()):
            if out == f or f in out.parents:
                raise InputError("out", f"{out} lies inside the {stage} folder {folder}: write the report elsewhere")


def _strip_rms(path: Path, focus_doc: dict) -> list:
    """Each focus strip's RMS deviation (mm) from the inspection's aligned cloud ``path``
    (collector frame, ``deviation`` in m)."""
    from ..io.scans import read_points

    points, props = read_points(path)
    if "deviation" not in props:
        raise FileFormatError(path, "has no 'deviation' property (not written by troughscan inspect?)")
    z = [float(s["z_m"]) for s in focus_doc.get("strips", [])]
    return strip_rms_deviation_mm(points, props["deviation"], z, float(focus_doc.get("width_m", 0.05)))


def add_verdict_section(rep: HtmlReport, v: Verdict, prefix: str = "") -> None:
    """The verdict: PASS/FAIL in one sentence, then every check with its margin."""
    rep.heading("Verdict against the tolerances", id=f"{prefix}verdict")
    rep.paragraph(v.summary(), cls="note" if not v.checks else ("good" if v.passed else "bad"))
    t = v.tolerances
    rep.table(
        f"{prefix}verdict",
        f"Each check: pass when measured ≤ tolerance; margin = tolerance − measured (tolerances: RMS deviation "
        f"{t.rms_deviation_mm:g} mm, |Δx| {t.abs_delta_x_mm:g} mm; set them in the [tolerances] table of --config)",
        ["quantity", "where", "measured (mm)", "tolerance (mm)", "margin (mm)", "result"],
        [
            [c.quantity, c.where, c.measured, c.tolerance, c.margin]
            + ["pass" if c.passed else ("not measured" if c.measured is None else "FAIL")]
            for c in v.checks
        ],
    )


def write_user_report(
    out,
    *,
    registration_dir=None,
    inspection_dir=None,
    focus_dir=None,
    surface_dir=None,
    optics_dir=None,
    compare_paper: bool = False,
    tolerances: Tolerances | dict | None = None,
    title: str = "troughscan report",
    argv=None,
) -> UserReport:
    """Write the user's report ``out`` (HTML) and its CSV folder ``tables_folder(out)``.

    Parameters
    ----------
    out : path-like
        The page to write, ``F.html``; the tables go to ``F_tables/<table id>.csv``.
    registration_dir, inspection_dir, focus_dir : path-like, optional
        Output folders of ``register`` (``registration.json``), ``inspect`` (``inspection.json``,
        and ``aligned.ply`` for the per-strip RMS) and ``focus`` (``focus.json``); at least one.
        Every PNG of a folder is embedded; its ``manifest.json`` gives the provenance.
    surface_dir, optics_dir : path-like, optional
        Output folders of ``surface`` (``surface.json``) and ``optics`` (``optics.json``).
    compare_paper : bool
        Print the paper's values (Guidi et al. 2020, Tables 3, 5, 6) beside ours.
    tolerances : Tolerances or dict, optional
        The verdict's tolerances (mm; a dict is the ``[tolerances]`` table); default :class:`Tolerances`.
    title : str
        The page's title.
    argv : sequence of str, optional
        The command line recorded in the tables folder's manifest (default ``sys.argv[1:]``).

    Returns
    -------
    UserReport
        The paths written and the verdict.
    """
    given = (
        ("registration", registration_dir),
        ("inspection", inspection_dir),
        ("focus", focus_dir),
        ("surface", surface_dir),
        ("optics", optics_dir),
    )
    folders = {s: d for s, d in given if d is not None}
    if not folders:
        raise InputError(
            "registration_dir", "give at least one of the register/inspect/focus/surface/optics output directories"
        )
    tol = tolerances if isinstance(tolerances, Tolerances) else Tolerances.from_dict(dict(tolerances or {}))
    html_path = Path(out)
    tables_dir = tables_folder(html_path)
    _check_outputs(html_path, tables_dir, folders)
    docs = {s: _stage_json(s, d) for s, d in folders.items()}
    read = [Path(d) / STAGE_FILES[s][0] for s, d in folders.items()]
    provenances = [stage_provenance(s, d) for s, d in folders.items()]
    read += [p.folder / MANIFEST for p in provenances if p.has_manifest]
    strip_rms = None
    aligned = None if inspection_dir is None else Path(inspection_dir) / "aligned.ply"
    if "focus" in docs and aligned is not None and aligned.is_file():
        strip_rms = _strip_rms(aligned, docs["focus"])
        read.append(aligned)
    v = verdict(docs.get("inspection"), docs.get("focus"), tol, strip_rms_mm=strip_rms)

    rep = HtmlReport(title)
    intro = "Measured with troughscan from the folders " + ", ".join(f"{s}: {d}" for s, d in folders.items())
    intro += f". Every table is also a CSV file in {tables_dir.name}/."
    if compare_paper:
        intro += " The paper's values (Guidi et al., Energies 2020, 13, 5607) are printed beside ours."
    rep.paragraph(intro, cls="note")
    add_verdict_section(rep, v)
    if "registration" in docs:
        add_registration_section(rep, docs["registration"], Path(folders["registration"]), compare_paper=compare_paper)
    if "inspection" in docs:
        from . import paper

        add_inspection_section(
            rep,
            docs["inspection"],
            Path(folders["inspection"]),
            "Table 5",
            paper_table=paper.TABLE_5 if compare_paper else None,
        )
    if "focus" in docs:
        add_focus_section(rep, docs["focus"], Path(folders["focus"]), compare_paper=compare_paper)
    if "surface" in docs:
        add_surface_section(rep, docs["surface"], Path(folders["surface"]))
    if "optics" in docs:
        add_optics_section(rep, docs["optics"], Path(folders["optics"]))
    add_provenance_section(rep, provenances)
    options = {f"{s}_dir": str(d) for s, d in folders.items()}
    options.update({"out": str(html_path), "compare_paper": bool(compare_paper), "tolerances": tol.to_dict()})
    with RunFolder(tables_dir, command="report", argv=argv, options=options, inputs=read, overwrite=True) as run:
        write_tables_csv(rep.tables, run.path)
        run.results.update(v.results())
    rep.write(html_path)
    csvs = {t.id: tables_dir / t.file_name for t in rep.tables}
    return UserReport(html_path, tables_dir, csvs, v)
