"""The paper's whole study, end to end, on the simulated prototype: ``troughscan demo``.

For each load case (gravity; gravity + torsion):

1. the **reference** (the FE model's role): the collector under the load case;
2. the **as built** collector: the reference plus the deviations the paper found
   (:mod:`troughscan.as_built`), scanned from the 12 stations with the paper material;
3. **registration** of the 12 scans from their approximate station poses (Table 3, Fig. 5a);
4. **inspection**: best-fit of the merged cloud to the reference, gate ±20 cm (Tables 5/7,
   Figs. 10/11, 16/17);
5. **focus**: strip parabola fits on the aligned cloud (Table 6, Figs. 14–15);
6. **known truth**: because the scene is simulated, every step is compared with what was planted.

:func:`run_study` returns a :class:`StudyResult`; :meth:`StudyResult.write` writes
``results.json``, ``report.html``, ``config.toml`` and each stage's files. Frames: world =
the reference scan's approximate pose frame (what registration gives); collector = reference frame.
"""

from __future__ import annotations

import json
import math
import platform
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..collector.as_built import AsBuilt
from ..scanner.campaign import Campaign, PoseError
from ..collector.model import Collector
from .config import StudyConfig
from ..errors import InputError
from ..focus.strips import PAPER_STRIP_Z, strip_focus
from ..io._atomic import write_text_atomic
from ..collector.loads import Dent
from ..geometry.parts import Part
from ..progress import progress_bar
from ..scanner.instrument import Scanner
from ..scanner.simulate import load_case
from ..geometry.transforms import apply, in_box, invert, rotation_angle_deg

#: The paper's table for each load case.
PAPER_TABLE = {"gravity": ("Table 5", "TABLE_5"), "torsion": ("Table 7", "TABLE_7")}
#: Resolution 1/k of the quick mode (CI smoke runs).
QUICK_RESOLUTION = 32
#: Reference scan (0-based): the paper's scan 2.
REFERENCE_SCAN = 1


@dataclass
class CaseResult:
    """Everything one load case produced (arrays kept for figures; ``summary`` is JSON-ready)."""

    name: str
    registration: object
    inspection: object
    focus: object
    summary: dict
    cloud: np.ndarray
    seconds: dict


@dataclass
class StudyResult:
    """The study: per load case results, the configuration and the run's facts."""

    config: StudyConfig
    cases: dict
    run: dict = field(default_factory=dict)

    def to_json_dict(self) -> dict:
        doc = {name: case.summary for name, case in self.cases.items()}
        doc["run"] = self.run
        doc["config"] = self.config.to_dict()
        return doc

    def write(self, out_dir, *, figures: bool = True) -> Path:
        """Write ``results.json``, ``config.toml``, the per-stage files and ``report.html``."""
        from .study_report import write_study_report

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.config.save(out / "config.toml")
        for name, case in self.cases.items():
            _write_case_files(case, out / name, figures=figures)
        write_text_atomic(out / "results.json", json.dumps(_jsonable(self.to_json_dict()), indent=1, allow_nan=False))
        return write_study_report(self, out)


def _jsonable(obj):
    """JSON has no NaN: None in its place; numpy scalars to Python."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return None if not math.isfinite(v) else v
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def _write_case_files(case: CaseResult, out: Path, *, figures: bool) -> None:
    from ..inspection.maps import save_deviation_maps
    from ..registration.register import plot_residual_histograms, write_registration_json

    (out / "registration").mkdir(parents=True, exist_ok=True)
    write_registration_json(case.registration, out / "registration" / "registration.json")
    (out / "inspection").mkdir(parents=True, exist_ok=True)
    from ..inspection.bestfit import write_inspection_json

    write_inspection_json(out / "inspection" / "inspection.json", case.inspection)
    (out / "focus").mkdir(parents=True, exist_ok=True)
    if figures:
        names = [Path(str(e["file"])).stem for e in case.summary["registration"]["scans"]]
        plot_residual_histograms(case.registration, out / "registration" / "residual_histograms.png", names=names)
        save_deviation_maps(out / "inspection", case.inspection.aligned(case.cloud), case.inspection,
                            uncertainty_mm=case.registration.uncertainty_mm)
        case.focus.save(out / "focus")
    else:
        case.focus.save_json(out / "focus" / "focus.json")


def build_scanner(cfg: StudyConfig) -> Scanner:
    sc = dict(cfg.scanner)
    if cfg.quick:
        sc.setdefault("resolution", QUICK_RESOLUTION)
    er = sc.pop("elevation_range_deg", (-45.0, 45.0))
    return Scanner.focus3d_120s(resolution=int(sc.pop("resolution", 8)), quality=int(sc.pop("quality", 4)),
                                elevation_range=None if er is None else tuple(er))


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


def run_study(config: Optional[StudyConfig] = None, *, progress: Optional[Callable[[str], None]] = None,
              bars: bool = False) -> StudyResult:
    """Run the study described by ``config`` (default: the paper's, at resolution 1/8).

    ``progress(message)`` is called at the start of each stage; ``bars`` draws progress bars on
    stderr for the long stages (scanning, registration). Quiet by default.
    """
    from .. import __version__

    cfg = config or StudyConfig()
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    collector = Collector.from_dict({**Collector.paper_prototype().to_dict(), **cfg.collector}) if cfg.collector \
        else Collector.paper_prototype()
    scanner = build_scanner(cfg)
    as_built = build_as_built(cfg)
    cases = {}
    for name in cfg.load_cases:
        cases[name] = run_case(name, cfg, collector, scanner, as_built, say, bars)
    import numpy
    import scipy

    run = {"troughscan_version": __version__, "numpy_version": numpy.__version__, "scipy_version": scipy.__version__,
           "python": platform.python_version(), "machine": platform.machine(), "seed": int(cfg.seed),
           "resolution": int(scanner.resolution), "quality": int(scanner.quality), "quick": bool(cfg.quick),
           "seconds_total": round(time.perf_counter() - t0, 2),
           "seconds": {n: c.seconds for n, c in cases.items()}}
    return StudyResult(cfg, cases, run)


def run_case(name: str, cfg: StudyConfig, collector: Collector, scanner: Scanner, as_built: AsBuilt,
             say: Callable[[str], None], bars: bool = False) -> CaseResult:
    """One load case: reference, as built, scans, registration, inspection, focus, truth."""
    from ..inspection.bestfit import inspect
    from ..registration.register import merge_scans, register_scans

    seconds = {}
    t = time.perf_counter()
    say(f"{name}: building the reference and the as-built collector")
    ref_load = load_case(name)
    reference = collector.mesh(load=ref_load).select(Part.structure())
    scene = collector.mesh(load=as_built.load(ref_load))
    st = dict(cfg.stations)
    pe = st.pop("pose_error", None)
    campaign = Campaign.paper(collector, scanner, seed=cfg.seed, pose_error=PoseError(**pe) if pe else PoseError(), **st)
    say(f"{name}: scanning {len(campaign)} stations at 1/{scanner.resolution}")
    with progress_bar(len(campaign), f"{name}: scanning", bars) as bar:
        scans = campaign.simulate(scene, seed=cfg.seed, corner_z=collector.rib_z, progress=bar)
    seconds["simulate"] = time.perf_counter() - t

    t = time.perf_counter()
    say(f"{name}: registering")
    region = _collector_box(collector, margin=0.35)
    reg_kw = {"reference": REFERENCE_SCAN, "residual_region": region, **cfg.registration}
    with progress_bar(3 * len(scans) + 1, f"{name}: registering", bars, unit="step") as bar:
        reg = register_scans(scans, progress=bar, **reg_kw)
    seconds["registration"] = time.perf_counter() - t

    t = time.perf_counter()
    say(f"{name}: best-fit to the reference")
    cloud, scan_id = merge_scans(scans, reg.T_world_scan, region=region)
    truth_points, truth_parts = _merged_truth(scans, reg.T_world_scan, region)
    ins_kw = {"gate": 0.20, **cfg.inspection}
    with warnings.catch_warnings(record=True) as caught:
        # The reference's preparation (normals turned to the focus side) is reported, not warned.
        warnings.simplefilter("always")
        ins = inspect(cloud, reference, **ins_kw)
    notes = [str(w.message) for w in caught]
    seconds["inspection"] = time.perf_counter() - t

    t = time.perf_counter()
    say(f"{name}: strip focus fits")
    aligned = ins.aligned(cloud)
    fkw = {"z": PAPER_STRIP_Z, "rear_offset": collector.rear_offset,
           "alignment_displacement": float(ins.statistics.mean_mm) * 1e-3,
           "nominal_focal_length": collector.focal_length, **cfg.focus}
    foc = strip_focus(aligned, **fkw)
    seconds["focus"] = time.perf_counter() - t

    t = time.perf_counter()
    truth = _truth(name, scans, reg, ins, foc, reference, truth_points, truth_parts, aligned, as_built, collector, fkw)
    seconds["truth"] = time.perf_counter() - t
    seconds = {k: round(v, 2) for k, v in seconds.items()}

    summary = {"registration": reg.to_dict([s.name for s in scans]), "inspection": ins.summary(),
               "focus": foc.to_json_dict(), "truth": truth, "seconds": seconds,
               "points": {"scanned": int(sum(len(s) for s in scans)), "merged_collector": int(len(cloud))},
               "notes": notes}
    return CaseResult(name, reg, ins, foc, summary, cloud, seconds)


def _collector_box(collector: Collector, margin: float):
    """World box around the structure, floor cut off (m): what the paper cropped to."""
    from ..registration.register import collector_region

    return collector_region(collector.to_dict(), margin=margin)


def _merged_truth(scans, T_world_scan, region):
    """The true hit point (collector frame) and part of every merged point, in merge order."""
    pts, parts = [], []
    for s, T in zip(scans, T_world_scan):
        keep = in_box(T, s.points, region[0], region[1])  # the mask merge_scans applies
        pts.append(s.truth.point_world[keep])
        parts.append(s.truth.part[keep])
    return np.concatenate(pts), np.concatenate(parts)


def _pose_error(T_est: np.ndarray, T_true: np.ndarray, probe: np.ndarray) -> dict:
    """Rotation error (deg) and the largest displacement of the probe points (mm)."""
    dT = invert(T_true) @ T_est
    disp = np.linalg.norm(apply(T_est, probe) - apply(T_true, probe), axis=1)
    return {"rotation_deg": rotation_angle_deg(dT[:3, :3]), "max_displacement_mm": 1e3 * float(disp.max()),
            "translation_mm": 1e3 * float(np.linalg.norm(dT[:3, 3]))}


def _truth(name, scans, reg, ins, foc, reference, truth_points, truth_parts, aligned, as_built, collector, fkw) -> dict:
    """Planted vs recovered: poses, best-fit transform, dents, focal lengths."""
    half = collector.length / 2
    w = collector.aperture / 2
    probe = np.array([[collector.surface_x(y), y, z] for y in (-w, 0.0, w) for z in (-half, 0.0, half)])
    ref = REFERENCE_SCAN
    T_true = [s.truth.T_world_scan for s in scans]
    poses = []
    for k, s in enumerate(scans):
        T_true_rel = invert(T_true[ref]) @ T_true[k]
        e = _pose_error(reg.T_reference_scan(k), T_true_rel, apply(invert(T_true[k]), probe))
        poses.append({"scan": s.name, **e})
    # World (registration) frame = the reference scan's approximate pose; the true map to the
    # collector frame follows from the reference scan's true pose.
    T_collector_world = T_true[ref] @ invert(scans[ref].T_world_scan)
    bestfit = _pose_error(ins.T_reference_cloud, T_collector_world, apply(invert(T_collector_world), probe))

    # Deviation truth: signed distance of the noise-free hit points to the reference, both with
    # the ideal alignment and with the alignment the best-fit found (which absorbs part of the
    # as-built shape: the rigid fit of a non-rigid deviation). "measured − as aligned" is then
    # what the measurement itself (noise, artifacts, registration) adds.
    T_align_error = ins.T_reference_cloud @ invert(T_collector_world)
    truth_aligned = apply(T_align_error, truth_points)
    index = ins.reference_index if ins.reference_index is not None else _reference_index(reference)
    ys, zs, _ = collector.surface_coordinates(truth_points)
    dents = []
    for d in as_built.dents:
        yc, zc = d.center_yz
        # Rear-face points whose surface coordinates lie within half the dent radius of its centre.
        arc = np.abs(collector.arc_length(ys) - collector.arc_length(np.asarray(yc)))
        inside = np.flatnonzero((np.hypot(arc, zs - zc) < 0.5 * d.radius) & ins.analyzed & (truth_parts == Part.REAR))
        n = int(inside.size)

        def mean_mm(v):
            return 1e3 * float(np.nanmean(v)) if n else None

        dents.append({"center_yz_m": [yc, zc], "radius_m": d.radius, "amplitude_mm": 1e3 * d.amplitude, "points": n,
                      "true_mean_deviation_mm": mean_mm(index.closest_points(truth_points[inside]).signed_distance),
                      "true_mean_deviation_as_aligned_mm":
                          mean_mm(index.closest_points(truth_aligned[inside]).signed_distance),
                      "measured_mean_deviation_mm": mean_mm(ins.deviation[inside]),
                      "measured_sigma_mm": 1e3 * float(np.nanstd(ins.deviation[inside])) if n else None})
    # Measured minus true deviation over (a fixed subsample of at most 10⁶ of) the analysed points.
    analyzed = np.flatnonzero(ins.analyzed & np.isfinite(ins.deviation))
    analyzed = analyzed[:: max(1, analyzed.size // 1_000_000)]
    true_dev_aligned = index.closest_points(truth_aligned[analyzed]).signed_distance
    ok = np.isfinite(true_dev_aligned)
    err = ins.deviation[analyzed][ok] - true_dev_aligned[ok]

    # Focal lengths: planted; the same fit on the noise-free points (ideal alignment, and as
    # aligned), ribs removed by their labels and no outlier clipping (noise-free, a dent would
    # otherwise be clipped as an outlier while the measurement cannot tell it from noise); the
    # measurement.
    truth_kw = {**fkw, "alignment_displacement": 0.0, "parts": truth_parts, "sigma_clip": None}
    fit_ideal = strip_focus(truth_points, **truth_kw)
    fit_aligned = strip_focus(truth_aligned, **truth_kw)
    strips = []
    for row, ideal, al in zip(foc.strips, fit_ideal.strips, fit_aligned.strips):
        strips.append({"z_m": row.z_m, "planted_focal_length_mm": 1e3 * float(as_built.focal_length_at(row.z_m)),
                       "noise_free_fit_focal_length_mm": ideal.focal_length_mm,
                       "noise_free_fit_as_aligned_mm": al.focal_length_mm,
                       "measured_focal_length_mm": row.focal_length_mm,
                       "measured_sigma_mm": row.focal_length_sigma_mm,
                       "error_vs_noise_free_as_aligned_mm": row.focal_length_mm - al.focal_length_mm,
                       "error_vs_planted_mm": row.focal_length_mm - 1e3 * float(as_built.focal_length_at(row.z_m))})
    return {"registration": poses, "bestfit": bestfit, "dents": dents, "focus": strips,
            "deviation_error": {"mean_mm": 1e3 * float(err.mean()), "sigma_mm": 1e3 * float(err.std()),
                                "median_abs_mm": 1e3 * float(np.median(np.abs(err))), "points": int(err.size),
                                "note": "measured minus true deviation of the analysed points, both at the "
                                        "best-fit alignment"},
            "as_built": as_built.to_dict()}


def _reference_index(reference):
    """The MeshIndex of the reference prepared as the inspection prepares it (same sign)."""
    from ..inspection.bestfit import prepare_reference

    _, index, _ = prepare_reference(reference, warn=False)
    return index
