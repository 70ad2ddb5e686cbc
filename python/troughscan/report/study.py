"""The paper's whole study, end to end, on the simulated prototype: ``troughscan demo``.

For each load case (gravity; gravity + torsion):

1. the **reference** (the FE model's role): the collector under the load case;
2. the **as built** collector: the reference plus the deviations the paper found
   (:mod:`troughscan.as_built`), scanned from the 12 stations with the paper material;
3. **registration** of the 12 scans from their approximate station poses (Table 3, Fig. 5a);
4. **inspection**: best-fit of the merged cloud to the reference, gate ±20 cm (Tables 5/7,
   Figs. 10/11, 16/17);
5. **focus**: strip parabola fits on the aligned cloud (Table 6, Figs. 14–15);
6. **surface**: the non-parametric shape model of the aligned cloud (deviation, slope deviations
   SDx/SDy with their posterior σ; :func:`troughscan.fit_surface`);
7. **optics**: the intercept factor γ of the measured surface by ray trace, its σ over posterior
   samples, the design's γ and the loss (:func:`troughscan.intercept_factor`);
8. **known truth**: because the scene is simulated, every step is compared with what was planted —
   the fitted surface with the exact planted one (:func:`~troughscan.collector.planted_surface.planted_surface`)
   and the measured γ with the planted surface's, traced the same way.

:func:`run_study` returns a :class:`StudyResult`; :meth:`StudyResult.write` writes
``results.json``, ``report.html``, ``config.toml`` and each stage's files. Frames: world =
the reference scan's approximate pose frame (what registration gives); collector = reference frame.
"""

from __future__ import annotations

import contextlib
import json
import platform
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..collector.as_built import AsBuilt
from ..collector.loads import Dent
from ..collector.model import Collector
from ..collector.planted_surface import planted_surface
from ..defaults import INSPECTION_GATE_M
from ..errors import InputError
from ..focus.parabola import alignment_displacement_m
from ..focus.strips import PAPER_STRIP_Z, strip_focus
from ..io._atomic import write_text_atomic
from ..io.run_folder import jsonable
from ..memory import check_run_memory
from ..progress import progress_bar
from ..scanner.campaign import Campaign, PoseError
from ..scanner.instrument import Scanner
from ..scanner.simulate import load_case
from ..scanner.store import ScanStore, scan_names, scan_point_counts
from .config import StudyConfig
from .truth import best_fit_frame, known_truth, merged_truth, optics_truth, surface_truth

__all__ = ["CaseResult", "StudyResult", "build_as_built", "build_scanner", "case_figures", "run_case", "run_study"]

#: Resolution 1/k of the quick mode (CI smoke runs).
QUICK_RESOLUTION = 32
#: Reference scan (0-based): the paper's scan 2.
REFERENCE_SCAN = 1
#: The optics stage of the quick mode: rays per trace and posterior samples traced (the full study takes
#: intercept_factor's defaults). 2e5 rays give γ to a Monte-Carlo standard error of ≈ √(γ(1−γ)/N) ≈ 3e-4.
QUICK_OPTICS = {"rays": 200_000, "samples": 8, "curve_rays": 50_000}
#: The surface model of the quick mode: lengthscales from 0.35 m (1746 basis functions instead of
#: fit_surface's 2352 at 0.3 m, about 2× faster to fit). Still below the planted dents' 0.40–0.45 m
#: radii: at 0.4 m (1306 functions, 5× faster) the model rounds the dents' slopes and γ comes out
#: 0.0006 high with a posterior σ of 0.0002 (measured on the quick demo's gravity case: 2.0 σ off).
QUICK_SURFACE = {"min_lengthscale": 0.35}


@dataclass
class CaseResult:
    """Everything one load case produced (arrays kept for figures; ``summary`` is JSON-ready)."""

    name: str
    registration: object
    inspection: object
    focus: object
    summary: dict
    #: The merged collector cloud in the reference (collector) frame: the inspection's aligned cloud
    #: (m), computed once for the focus, the surface, the figures and the comparison.
    aligned_cloud: np.ndarray
    seconds: dict
    surface: object = None
    optics: object = None
    #: The figures handed to a :class:`~troughscan.io.figure_pool.FigurePool` when the case was
    #: done, by stage folder (:func:`case_figures`); None: drawn when written.
    figures: dict | None = field(default=None, repr=False, compare=False)

    def cancel_figures(self) -> None:
        """Drop the figure jobs of :attr:`figures` that no worker has begun (figures not wanted); one
        already begun finishes in its worker, unused. The renderings stay usable: asked for their
        bytes later, they are drawn here."""
        for renderings in (self.figures or {}).values():
            for r in renderings:
                r.cancel()


@dataclass
class StudyResult:
    """The study: per load case results, the configuration and the run's facts."""

    config: StudyConfig
    cases: dict
    run: dict = field(default_factory=dict)
    #: Torsion minus gravity (:func:`troughscan.compare.demo.torsion_minus_gravity`) when both cases ran.
    comparison: object = None

    def to_json_dict(self) -> dict:
        doc = {name: case.summary for name, case in self.cases.items()}
        if self.comparison is not None:
            doc["torsion_minus_gravity"] = self.comparison.to_dict()
        doc["run"] = self.run
        doc["config"] = self.config.to_dict()
        return doc

    def write(self, out_dir, *, figures: bool = True, pool=None) -> Path:
        """Write ``results.json``, ``config.toml``, the per-stage files and ``report.html``.

        ``pool``: a :class:`~troughscan.io.figure_pool.FigurePool` whose workers render the figures
        not yet rendered (:func:`run_study`'s ``pool`` renders each case's when it is done) while
        this process writes the other files. Every file is written by this process, the report
        last; the files are the same with or without a pool. ``figures=False``: no figure files, and
        the figure jobs a pool has not begun are dropped (:meth:`CaseResult.cancel_figures`)."""
        from ..io.figure_pool import FigureWriter
        from .study_report import write_study_report

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.config.save(out / "config.toml")
        writer = FigureWriter(pool)
        if not figures:
            for case in self.cases.values():
                case.cancel_figures()
        for name, case in self.cases.items():
            _write_case_files(case, out / name, figures=figures, writer=writer)
        if self.comparison is not None:
            self.comparison.write(out / "compare", figures=figures, writer=writer)
        writer.finish()
        write_text_atomic(out / "results.json", json.dumps(jsonable(self.to_json_dict()), indent=1, allow_nan=False))
        return write_study_report(self, out)


def case_figures(case: CaseResult) -> dict[str, list]:
    """The figures of ``case`` that its results fix, as jobs (:mod:`troughscan.io.figure_jobs`) by
    stage folder: Fig. 5a, the inspection's maps, the focus figures, the optics' figures (the
    surface's come with its statistics, when written)."""
    from ..focus.figures import focus_figure_jobs
    from ..inspection.maps import deviation_map_jobs
    from ..optics.outputs import figure_jobs as optics_figure_jobs
    from ..registration.figures import residual_histograms_job

    names = [Path(str(e["file"])).stem for e in case.summary["registration"]["scans"]]
    aligned = case.aligned_cloud
    jobs = {
        "registration": [residual_histograms_job(case.registration, names)],
        "inspection": deviation_map_jobs(aligned, case.inspection, uncertainty_mm=case.registration.uncertainty_mm),
        "focus": focus_figure_jobs(case.focus),
    }
    if case.optics is not None:
        jobs["optics"] = optics_figure_jobs(case.optics, name=case.name)
    return jobs


def _write_case_files(case: CaseResult, out: Path, *, figures: bool, writer) -> None:
    """Each stage's files of one load case into ``out/registration``, ``out/inspection``, ``out/focus``,
    ``out/surface`` and ``out/optics``; the figures through the
    :class:`~troughscan.io.figure_pool.FigureWriter` ``writer``."""
    from ..inspection import write_inspection_json
    from ..optics import write_outputs as write_optics
    from ..registration import write_registration_json
    from ..surface import write_outputs as write_surface

    for stage in ("registration", "inspection", "focus"):
        (out / stage).mkdir(parents=True, exist_ok=True)
    if figures:
        jobs = case.figures if case.figures is not None else case_figures(case)
        for stage, stage_jobs in jobs.items():
            (out / stage).mkdir(parents=True, exist_ok=True)
            writer.add(out / stage, stage_jobs)
    write_registration_json(case.registration, out / "registration" / "registration.json")
    write_inspection_json(out / "inspection" / "inspection.json", case.inspection)
    case.focus.save_json(out / "focus" / "focus.json")
    if figures:
        case.focus.to_csv(out / "focus" / "focus.csv")
    if case.surface is not None:
        write_surface(out / "surface", case.surface, name=case.name, writer=writer, figures=figures)
    if case.optics is not None:
        write_optics(out / "optics", case.optics, name=case.name, figures=False)


def build_scanner(cfg: StudyConfig) -> Scanner:
    sc = dict(cfg.scanner)
    if cfg.quick:
        sc.setdefault("resolution", QUICK_RESOLUTION)
    er = sc.pop("elevation_range_deg", (-45.0, 45.0))
    return Scanner.focus3d_120s(
        resolution=int(sc.pop("resolution", 8)),
        quality=int(sc.pop("quality", 4)),
        elevation_range=None if er is None else tuple(er),
    )


def build_as_built(cfg: StudyConfig) -> AsBuilt:
    d = dict(cfg.as_built)
    kw = {}
    if "focal_knots" in d:
        kw["focal_knots"] = tuple(tuple(k) for k in d.pop("focal_knots"))
    if "dents" in d:
        kw["dents"] = tuple(Dent(**{k: v for k, v in dd.items() if k != "type"}) for dd in d.pop("dents"))
    if "torsion_stiffness_ratio" in d:
        kw["torsion_stiffness_ratio"] = float(d.pop("torsion_stiffness_ratio"))
    if d:
        raise InputError("as_built", f"unknown keys {sorted(d)}")
    return AsBuilt(**kw)


def run_study(
    config: StudyConfig | None = None,
    *,
    progress: Callable[[str], None] | None = None,
    bars: bool = False,
    pool=None,
    figures: bool = True,
) -> StudyResult:
    """Run the study described by ``config`` (default: the paper's, at resolution 1/8).

    ``progress(message)`` is called at the start of each stage; ``bars`` draws progress bars on
    stderr for the long stages (scanning, registration). Quiet by default. ``pool``: a
    :class:`~troughscan.io.figure_pool.FigurePool` that renders each case's figures as soon as the
    case is done, while the next one computes (:meth:`StudyResult.write` writes them, given the
    pool for the rest); the files are the same without one. ``figures=False``: nothing is handed to
    the pool (a study to be written with ``write(figures=False)``: no figure work at all).
    """
    from .. import __version__

    cfg = config or StudyConfig()
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    collector = (
        Collector.from_dict({**Collector.paper_prototype().to_dict(), **cfg.collector})
        if cfg.collector
        else Collector.paper_prototype()
    )
    scanner = build_scanner(cfg)
    as_built = build_as_built(cfg)
    # Refuse before any work a resolution whose streamed case cannot fit (the paper's two stations a bay),
    # with the pool's figure workers beside it (running whether or not they get figures to render).
    workers = int(getattr(pool, "workers", 0)) if pool is not None else 0
    check_run_memory(scanner, 2 * (len(collector.rib_z) - 1), figure_workers=workers)
    cases = {}
    for name in cfg.load_cases:
        cases[name] = run_case(name, cfg, collector, scanner, as_built, say, bars)
        if pool is not None and figures:
            cases[name].figures = {k: [pool.submit(j) for j in v] for k, v in case_figures(cases[name]).items()}
    comparison = None
    if "gravity" in cases and "torsion" in cases:
        from ..compare.demo import torsion_minus_gravity

        say("torsion minus gravity: comparing the two campaigns")
        comparison = torsion_minus_gravity(
            cases["gravity"], cases["torsion"], collector, as_built, load_case("torsion")
        )
    import numpy
    import scipy

    run = {
        "troughscan_version": __version__,
        "numpy_version": numpy.__version__,
        "scipy_version": scipy.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "seed": int(cfg.seed),
        "resolution": int(scanner.resolution),
        "quality": int(scanner.quality),
        "quick": bool(cfg.quick),
        "seconds_total": round(time.perf_counter() - t0, 2),
        "seconds": {n: c.seconds for n, c in cases.items()},
    }
    return StudyResult(cfg, cases, run, comparison)


def run_case(
    name: str,
    cfg: StudyConfig,
    collector: Collector,
    scanner: Scanner,
    as_built: AsBuilt,
    say: Callable[[str], None],
    bars: bool = False,
) -> CaseResult:
    """One load case: reference, as built, scans, registration, inspection, focus, surface, optics, truth."""
    seconds = {}
    # The scans go to disk as they are made and are read back one at a time (memory-mapped) by every
    # stage: never a whole campaign in memory (troughscan.memory); the files go when the case is done.
    # (removed in the background: the next case need not wait for the unlinks)
    scans = ScanStore()
    try:
        return _run_case(name, cfg, collector, scanner, as_built, say, bars, scans, seconds)
    finally:
        scans.close(wait=False)


def _run_case(name, cfg, collector, scanner, as_built, say, bars, scans, seconds) -> CaseResult:
    """:func:`run_case` with its scans going to the store ``scans``."""
    cpu = {}  # CPU seconds of each stage, beside its wall seconds
    from ..optics import intercept_factor
    from ..registration import collector_region, kept_indices, merge_scans, register_scans
    from ..surface import fit_surface

    with _timed(seconds, "simulate", cpu):
        say(f"{name}: building the reference and the as-built collector")
        reference = _reference_and_scans(name, cfg, collector, scanner, as_built, say, bars, scans)

    with _timed(seconds, "registration", cpu):
        say(f"{name}: registering")
        # World box around the structure, floor cut off (m): what the paper cropped to.
        region = collector_region(collector, margin=0.35)
        reg_kw = {"reference": REFERENCE_SCAN, "residual_region": region, **cfg.registration}
        with progress_bar(3 * len(scans) + 1, f"{name}: registering", bars, unit="step") as bar:
            reg = register_scans(scans, progress=bar, **reg_kw)

    with _timed(seconds, "inspection", cpu):
        say(f"{name}: best-fit to the reference")
        kept = kept_indices(scans, reg.T_world_scan, region=region)
        cloud, _ = merge_scans(scans, reg.T_world_scan, region=region, kept=kept)
        truth_points, truth_parts = merged_truth(scans, kept)
        ins, notes = _best_fit(cloud, reference, cfg)

    with _timed(seconds, "focus", cpu):
        say(f"{name}: strip focus fits")
        aligned = ins.aligned(cloud)
        fkw = {
            "z": PAPER_STRIP_Z,
            "rear_offset": collector.rear_offset,
            "alignment_displacement": alignment_displacement_m(ins.statistics.mean_mm),
            "nominal_focal_length": collector.focal_length,
            **cfg.focus,
        }
        # The best-fit as the alignment: Δx gets its alignment part and a total σ (focus.budget).
        foc = strip_focus(aligned, alignment=ins, **fkw)

    with _timed(seconds, "surface", cpu):
        say(f"{name}: surface model")
        surf = fit_surface(aligned, collector, **{**(QUICK_SURFACE if cfg.quick else {}), **cfg.surface})

    with _timed(seconds, "optics", cpu):
        say(f"{name}: ray trace of the measured surface")
        okw = optics_options(cfg)
        opt = intercept_factor(surf, **okw)

    with _timed(seconds, "truth", cpu):
        truth = known_truth(
            scans,
            reg,
            ins,
            foc,
            reference,
            truth_points,
            truth_parts,
            as_built,
            collector,
            fkw,
            reference_scan=REFERENCE_SCAN,
        )
        planted_load = as_built.load(load_case(name))
        T_aligned_collector = best_fit_frame(scans, ins, REFERENCE_SCAN)
        truth["surface"], truth["optics"] = shape_truth(surf, opt, collector, planted_load, T_aligned_collector, okw)
    seconds = {k: round(v, 2) for k, v in seconds.items()}

    summary = {
        "registration": reg.to_dict(scan_names(scans)),
        "inspection": ins.summary(),
        "focus": foc.to_json_dict(),
        "surface": surf.to_dict(),
        "optics": opt.to_dict(),
        "truth": truth,
        "seconds": seconds,
        # CPU use of each stage: 100 = one core busy all along, 200 = both of the project's 2 cores (issue 15)
        "cpu_percent": {k: round(100.0 * cpu[k] / max(seconds[k], 1e-9)) for k in seconds},
        "points": {"scanned": int(sum(scan_point_counts(scans))), "merged_collector": int(len(cloud))},
        "notes": notes,
    }
    return CaseResult(name, reg, ins, foc, summary, aligned, seconds, surf, opt)


def optics_options(cfg: StudyConfig) -> dict:
    """Keyword arguments of :func:`troughscan.intercept_factor` from the ``[optics]`` table (``sun`` as
    ``{shape, parameter}``), the quick mode's smaller trace (:data:`QUICK_OPTICS`) and the study's seed."""
    from ..optics import Sun

    okw = {"seed": int(cfg.seed), **(QUICK_OPTICS if cfg.quick else {}), **cfg.optics}
    if isinstance(okw.get("sun"), dict):
        try:
            okw["sun"] = Sun(**okw["sun"])
        except TypeError as exc:
            raise InputError("optics", f"sun: expected {{shape, parameter}} ({exc})") from None
    return okw


def shape_truth(surf, opt, collector, load, T_aligned_collector, okw: dict) -> tuple[dict, dict]:
    """The fitted surface and its γ against the exact planted surface (``load`` on ``collector``).

    The planted surface is sampled on the nodes of the grid the optics traced (the model's mean); the
    surface is compared in the best-fit's frame (``T_aligned_collector``, where the fitted cloud is),
    γ in the true collector frame (the real trough under its receiver) and as aligned, each traced
    with the measurement's sun, receiver and rays but without posterior samples or curves. Both reuse
    ``opt``'s trace of the design parabola (the same nodes, rays and optics: the same trace)."""
    from ..optics import intercept_factor

    grid = opt.grid
    aligned = planted_surface(collector, load, y=grid.y, z=grid.z, T_frame_collector=T_aligned_collector)
    true = planted_surface(collector, load, y=grid.y, z=grid.z, label="truth (true frame)")
    # σ at the same nodes: the optics asked the model for its grid at okw's spacing (or the model's default).
    spacing = {} if okw.get("spacing") is None else {"spacing": okw["spacing"]}
    s_d, s_dy, s_dz = surf.grid_sigma(**spacing)
    cos_phi = 1.0 / np.sqrt(1.0 + (grid.y / (2.0 * grid.focal_length)) ** 2)
    sigma = {"deviation": s_d, "sdx": cos_phi[:, None] * s_dy, "sdy": s_dz}
    surface = surface_truth(grid, sigma, aligned, statistics=surf.statistics(**spacing)["module"])
    pkw = {**okw, "samples": None, "curves": False, "design_from": opt}
    planted_doc = intercept_factor(true, **pkw).to_dict()
    aligned_doc = intercept_factor(aligned, **pkw).to_dict()
    return surface, optics_truth(opt.to_dict(), planted_doc, aligned_doc)


@contextlib.contextmanager
def _timed(seconds: dict, stage: str, cpu: dict | None = None):
    """Record the wall time (s) of the ``with`` block as ``seconds[stage]`` and, with ``cpu``, the CPU
    time the process spent in it (s, every thread: 2 × the wall time when both cores are busy) as
    ``cpu[stage]``."""
    t, c = time.perf_counter(), time.process_time()
    yield
    seconds[stage] = time.perf_counter() - t
    if cpu is not None:
        cpu[stage] = time.process_time() - c


def _reference_and_scans(name, cfg, collector, scanner, as_built, say, bars, store):
    """The reference mesh of the load case (structure only); the scans of the as-built collector from
    the paper's stations go into ``store`` one by one."""
    ref_load = load_case(name)
    # The structure alone (no room to build and cut away: the same arrays as the whole scene's
    # structure part).
    reference = collector.mesh(load=ref_load, include_room=False)
    scene = collector.mesh(load=as_built.load(ref_load))
    st = dict(cfg.stations)
    pe = st.pop("pose_error", None)
    campaign = Campaign.paper(
        collector, scanner, seed=cfg.seed, pose_error=PoseError(**pe) if pe else PoseError(), **st
    )
    say(f"{name}: scanning {len(campaign)} stations at 1/{scanner.resolution}")
    with progress_bar(len(campaign), f"{name}: scanning", bars) as bar:
        campaign.simulate(scene, seed=cfg.seed, corner_z=collector.rib_z, progress=bar, store=store)
    return reference


def _best_fit(cloud, reference, cfg):
    """The inspection of the merged cloud against the reference, and its warnings as notes."""
    from ..inspection import inspect

    ins_kw = {"gate": INSPECTION_GATE_M, **cfg.inspection}
    with warnings.catch_warnings(record=True) as caught:
        # The reference's preparation (normals turned to the focus side) is reported, not warned.
        warnings.simplefilter("always")
        ins = inspect(cloud, reference, **ins_kw)
    return ins, [str(w.message) for w in caught]
