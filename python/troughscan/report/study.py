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

import contextlib
import json
import math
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
from ..defaults import INSPECTION_GATE_M
from ..errors import InputError
from ..focus.parabola import alignment_displacement_m
from ..focus.strips import PAPER_STRIP_Z, strip_focus
from ..geometry.parts import Part
from ..io._atomic import write_text_atomic
from ..progress import progress_bar
from ..scanner.campaign import Campaign, PoseError
from ..scanner.instrument import Scanner
from ..scanner.simulate import load_case
from .config import StudyConfig
from .truth import known_truth, merged_truth

__all__ = ["CaseResult", "StudyResult", "build_as_built", "build_scanner", "run_case", "run_study"]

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
    """Each stage's files of one load case into ``out/registration``, ``out/inspection``, ``out/focus``."""
    from ..inspection import save_deviation_maps, write_inspection_json
    from ..registration import plot_residual_histograms, write_registration_json

    (out / "registration").mkdir(parents=True, exist_ok=True)
    write_registration_json(case.registration, out / "registration" / "registration.json")
    (out / "inspection").mkdir(parents=True, exist_ok=True)
    write_inspection_json(out / "inspection" / "inspection.json", case.inspection)
    (out / "focus").mkdir(parents=True, exist_ok=True)
    if figures:
        names = [Path(str(e["file"])).stem for e in case.summary["registration"]["scans"]]
        plot_residual_histograms(case.registration, out / "registration" / "residual_histograms.png", names=names)
        save_deviation_maps(
            out / "inspection",
            case.inspection.aligned(case.cloud),
            case.inspection,
            uncertainty_mm=case.registration.uncertainty_mm,
        )
        case.focus.save(out / "focus")
    else:
        case.focus.save_json(out / "focus" / "focus.json")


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
    config: StudyConfig | None = None, *, progress: Callable[[str], None] | None = None, bars: bool = False
) -> StudyResult:
    """Run the study described by ``config`` (default: the paper's, at resolution 1/8).

    ``progress(message)`` is called at the start of each stage; ``bars`` draws progress bars on
    stderr for the long stages (scanning, registration). Quiet by default.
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
    cases = {}
    for name in cfg.load_cases:
        cases[name] = run_case(name, cfg, collector, scanner, as_built, say, bars)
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
    return StudyResult(cfg, cases, run)


def run_case(
    name: str,
    cfg: StudyConfig,
    collector: Collector,
    scanner: Scanner,
    as_built: AsBuilt,
    say: Callable[[str], None],
    bars: bool = False,
) -> CaseResult:
    """One load case: reference, as built, scans, registration, inspection, focus, truth."""
    from ..registration import collector_region, merge_scans, register_scans

    seconds = {}
    with _timed(seconds, "simulate"):
        say(f"{name}: building the reference and the as-built collector")
        reference, scans = _reference_and_scans(name, cfg, collector, scanner, as_built, say, bars)

    with _timed(seconds, "registration"):
        say(f"{name}: registering")
        # World box around the structure, floor cut off (m): what the paper cropped to.
        region = collector_region(collector, margin=0.35)
        reg_kw = {"reference": REFERENCE_SCAN, "residual_region": region, **cfg.registration}
        with progress_bar(3 * len(scans) + 1, f"{name}: registering", bars, unit="step") as bar:
            reg = register_scans(scans, progress=bar, **reg_kw)

    with _timed(seconds, "inspection"):
        say(f"{name}: best-fit to the reference")
        cloud, _ = merge_scans(scans, reg.T_world_scan, region=region)
        truth_points, truth_parts = merged_truth(scans, reg.T_world_scan, region)
        ins, notes = _best_fit(cloud, reference, cfg)

    with _timed(seconds, "focus"):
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

    with _timed(seconds, "truth"):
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
    seconds = {k: round(v, 2) for k, v in seconds.items()}

    summary = {
        "registration": reg.to_dict([s.name for s in scans]),
        "inspection": ins.summary(),
        "focus": foc.to_json_dict(),
        "truth": truth,
        "seconds": seconds,
        "points": {"scanned": int(sum(len(s) for s in scans)), "merged_collector": int(len(cloud))},
        "notes": notes,
    }
    return CaseResult(name, reg, ins, foc, summary, cloud, seconds)


@contextlib.contextmanager
def _timed(seconds: dict, stage: str):
    """Record the wall time (s) of the ``with`` block as ``seconds[stage]``."""
    t = time.perf_counter()
    yield
    seconds[stage] = time.perf_counter() - t


def _reference_and_scans(name, cfg, collector, scanner, as_built, say, bars):
    """The reference mesh of the load case (structure only) and the scans of the as-built collector
    from the paper's stations."""
    ref_load = load_case(name)
    reference = collector.mesh(load=ref_load).select(Part.structure())
    scene = collector.mesh(load=as_built.load(ref_load))
    st = dict(cfg.stations)
    pe = st.pop("pose_error", None)
    campaign = Campaign.paper(
        collector, scanner, seed=cfg.seed, pose_error=PoseError(**pe) if pe else PoseError(), **st
    )
    say(f"{name}: scanning {len(campaign)} stations at 1/{scanner.resolution}")
    with progress_bar(len(campaign), f"{name}: scanning", bars) as bar:
        scans = campaign.simulate(scene, seed=cfg.seed, corner_z=collector.rib_z, progress=bar)
    return reference, scans


def _best_fit(cloud, reference, cfg):
    """The inspection of the merged cloud against the reference, and its warnings as notes."""
    from ..inspection import inspect

    ins_kw = {"gate": INSPECTION_GATE_M, **cfg.inspection}
    with warnings.catch_warnings(record=True) as caught:
        # The reference's preparation (normals turned to the focus side) is reported, not warned.
        warnings.simplefilter("always")
        ins = inspect(cloud, reference, **ins_kw)
    return ins, [str(w.message) for w in caught]
