"""A simulated solar field to run ``troughscan field`` on: N collectors, each with its own planted
shape errors, scanned by the paper's campaign, the truth recorded.

Each collector is the paper's trough (its length and ribs may be shortened for quick fields: ribs
every 2 m, two stations per bay) under gravity plus its own draws (:func:`planted_load`):

- a focal-length change Δf, uniform in ±:data:`MAX_FOCAL_CHANGE_M`;
- a twist (torsion, one end fixed), its end rotation uniform in [0, :data:`MAX_TWIST_RAD`];
- 0–2 dents, amplitude −4…−10 mm (toward the scanners, as the paper's), radius 0.3–0.5 m.

The reference model every collector is run against is the design under gravity (what an owner's
FE model is): the planted errors are what the field should find. Each collector's folder holds what
``troughscan simulate`` writes (``scan_NN.ply``, ``reference.ply``, ``campaign.json``,
``manifest.json``); the field's folder adds ``FIELD.toml`` (positions in rows of a loop: x east
along the row, rows :data:`ROW_SPACING_M` apart northward) and ``truth.json``: per collector the
planted load and the γ of the planted surface traced with :data:`TRUTH_RAYS` rays (its optical loss
and that loss's Monte-Carlo standard error), the ranking's truth.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ..collector.loads import Dent, FocalLengthChange, GravitySag, LoadCase, Torsion
from ..collector.model import Collector
from ..errors import InputError
from ..io._atomic import write_text_atomic
from ..io.run_folder import RunFolder
from .spec import FIELD_FILE

__all__ = [
    "MAX_FOCAL_CHANGE_M",
    "MAX_TWIST_RAD",
    "ROW_SPACING_M",
    "TRUTH_RAYS",
    "field_collector",
    "planted_load",
    "planted_optics",
    "planted_optics_as_aligned",
    "simulate_field",
]

#: Largest planted focal-length change (m).
MAX_FOCAL_CHANGE_M = 0.020
#: Largest planted end rotation of the twist (rad).
MAX_TWIST_RAD = 0.004
#: North–south distance between rows of the simulated field (m), a 50 MW plant's typical spacing.
ROW_SPACING_M = 17.3
#: Collectors per row of the simulated field.
ROW_LENGTH = 4
#: Rays of the planted surface's trace (its γ's Monte-Carlo error ~ √(γ(1−γ)/rays) ≤ 2.5e-4).
TRUTH_RAYS = 1_000_000


def field_collector(length_m: float = 12.0) -> Collector:
    """The paper's trough shortened to ``length_m`` (an even number of metres ≥ 4; ribs every 2 m)."""
    if not (4.0 <= length_m <= 12.0) or abs(length_m / 2 - round(length_m / 2)) > 1e-9:
        raise InputError("length", f"expected an even length of 4–12 m (ribs every 2 m), got {length_m!r}")
    half = length_m / 2
    ribs = tuple(-half + 2.0 * k for k in range(int(round(length_m / 2)) + 1))
    return Collector(length=float(length_m), rib_z=ribs)


def planted_load(collector: Collector, rng: np.random.Generator) -> tuple[LoadCase, dict]:
    """Gravity plus one collector's drawn shape errors (see the module doc); returns the load case and
    its description for ``truth.json`` (mm, mrad)."""
    df = float(rng.uniform(-MAX_FOCAL_CHANGE_M, MAX_FOCAL_CHANGE_M))
    twist = float(rng.uniform(0.0, MAX_TWIST_RAD))
    fields = [GravitySag(), FocalLengthChange(collector.focal_length + df), Torsion(twist)]
    dents = []
    for _ in range(int(rng.integers(0, 3))):
        y = float(rng.uniform(-0.35, 0.35) * collector.aperture)
        z = float(rng.uniform(-0.5, 0.5) * (collector.length - 1.0))
        dent = Dent(float(rng.uniform(-0.010, -0.004)), (y, z), float(rng.uniform(0.3, 0.5)))
        fields.append(dent)
        dents.append({"amplitude_mm": 1e3 * dent.amplitude, "center_yz_m": [y, z], "radius_m": dent.radius})
    truth = {"focal_length_change_mm": 1e3 * df, "twist_end_rotation_mrad": 1e3 * twist, "dents": dents}
    return LoadCase(fields, name="field"), truth


def planted_optics(collector: Collector, load: LoadCase, *, rays: int = TRUTH_RAYS, receiver_diameter=0.07) -> dict:
    """γ of the planted surface (collector frame, the design's receiver on the focal line), the
    design's, the optical loss Δγ and its Monte-Carlo standard error."""
    from ..collector.planted_surface import planted_surface
    from ..optics import intercept_factor

    res = intercept_factor(
        planted_surface(collector, load), receiver_diameter=receiver_diameter, rays=rays, curves=False
    )
    return {
        "intercept_factor": res.gamma,
        "intercept_factor_design": res.gamma_design,
        "optical_loss": res.loss,
        "optical_loss_se": res.loss_se,
        "rays": rays,
    }


def planted_optics_as_aligned(field_dir, collector_id: str, run_folder, *, rays: int = TRUTH_RAYS) -> dict:
    """The planted surface's optics in the frame the run's best-fit put the cloud in — what the run's
    γ measures (:func:`planted_optics` is the true frame's).

    A rigid best-fit to the design absorbs part of a focal-length change as a shift of the vertex
    along x, so the receiver on the design focal line of the aligned frame is defocused by more (or
    less) than Δf: the measured loss is that of the planted surface as aligned. The frame is
    ``T_aligned_collector = T_reference_cloud · T_world_collector``, the registration's world being
    the reference scan's approximate pose (:func:`troughscan.report.truth.best_fit_frame`). The
    trough is symmetric under a half turn about x (y → −y, z → −z); an alignment that lands on the
    turned pose is turned back first (γ is the same under that symmetry, for a sun on the axis).
    """
    from ..collector.planted_surface import planted_surface
    from ..geometry.transforms import invert
    from ..io.run_folder import read_manifest
    from ..optics import intercept_factor

    field_dir, run_folder = Path(field_dir), Path(run_folder)
    truth = json.loads((field_dir / "truth.json").read_text(encoding="utf-8"))
    entry = next((t for t in truth["collectors"] if t["id"] == collector_id), None)
    if entry is None:
        raise InputError("collector_id", f"{collector_id!r} is not in {field_dir / 'truth.json'}")
    collector = Collector.from_dict(truth["collector"])
    k = int(read_manifest(run_folder)["options"]["reference_scan"])
    scan = json.loads((field_dir / collector_id / "campaign.json").read_text(encoding="utf-8"))["scans"][k]
    T_collector_world = np.asarray(scan["T_world_scan"]) @ invert(np.asarray(scan["T_world_scan_approx"]))
    T_reference_cloud = np.asarray(
        json.loads((run_folder / "alignment" / "T_reference_cloud.json").read_text(encoding="utf-8"))
    )
    T = T_reference_cloud @ invert(T_collector_world)
    if T[1, 1] < 0.0 and T[2, 2] < 0.0:  # the half turn about x
        T = np.diag([1.0, -1.0, -1.0, 1.0]) @ T
    load = LoadCase.from_dict(entry["load"])
    res = intercept_factor(planted_surface(collector, load, T_frame_collector=T), rays=rays, curves=False)
    return {"intercept_factor": res.gamma, "optical_loss": res.loss, "optical_loss_se": res.loss_se}


def simulate_field(
    collectors: int,
    out,
    *,
    resolution: int = 32,
    quality: int = 4,
    seed: int = 0,
    length_m: float = 12.0,
    options: dict | None = None,
    truth_rays: int = TRUTH_RAYS,
    overwrite: bool = False,
    progress=None,
    argv=None,
) -> Path:
    """Simulate a field of ``collectors`` collectors into the folder ``out`` (written as one unit);
    returns the path of its ``FIELD.toml``.

    Parameters
    ----------
    collectors : int
        How many (≥ 1); ids ``C001``, ``C002``, …
    resolution, quality : int
        The scanner's resolution 1/K and quality (Focus3D).
    seed : int
        Fixes every collector's shape errors and scans (collector k uses seed + k).
    length_m : float
        Collector length (m), 4–12, even (:func:`field_collector`).
    options : dict, optional
        ``troughscan run`` options for the field's ``[options]`` (e.g. fewer rays for a quick run).
    truth_rays : int
        Rays of each planted surface's trace.
    progress : callable(done, total), optional
    """
    import tomli_w

    from ..geometry.parts import Part
    from ..scanner.instrument import Scanner
    from ..scanner.simulate import CampaignWriter, oriented_reference, simulate_campaign

    if isinstance(collectors, bool) or not isinstance(collectors, int) or collectors < 1:
        raise InputError("collectors", f"expected an integer ≥ 1, got {collectors!r}")
    collector = field_collector(length_m)
    scanner = Scanner.focus3d_120s(resolution=resolution, quality=quality)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xF1E1D]))
    opts = {"command": "simulate-field", "collectors": collectors, "resolution": resolution, "quality": quality}
    opts |= {"seed": seed, "length_m": length_m, "options": dict(options or {}), "truth_rays": truth_rays}
    with RunFolder(out, command="simulate-field", argv=argv, options=opts, overwrite=overwrite) as unit:
        # The owner's model: the design under gravity, one file for the whole field.
        design = oriented_reference(collector.mesh(load=LoadCase.gravity()).select(Part.structure()))
        design.save(unit.path / "reference.ply")
        entries, truth = [], []
        for k in range(collectors):
            cid = f"C{k + 1:03d}"
            load, planted = planted_load(collector, rng)
            position = [(k % ROW_LENGTH) * (collector.length + 1.0), (k // ROW_LENGTH) * ROW_SPACING_M]
            with unit.stage(cid, command="simulate") as stage:
                writer = CampaignWriter(stage.path)
                sim = simulate_campaign(collector, load=load, scanner=scanner, seed=int(seed) + k, store=writer)
                # reference.ply beside the scans is the design's too (a campaign folder runs alone).
                writer.finish(dataclasses.replace(sim, reference=design))
                stage.results.update({"scans": len(writer), "points": sum(writer.point_counts)})
            planted |= planted_optics(collector, load, rays=truth_rays)
            truth.append({"id": cid, "position_m": position, "seed": int(seed) + k, **planted, "load": load.to_dict()})
            entries.append(
                {"id": cid, "position": position, "scans": f"{cid}/campaign.json", "reference": "reference.ply"}
            )
            if progress is not None:
                progress(k + 1, collectors)
        doc = {"name": f"simulated field of {collectors} (seed {seed})"}
        if options:
            doc["options"] = dict(options)
        doc["collector"] = entries
        write_text_atomic(unit.path / FIELD_FILE, tomli_w.dumps(doc))
        write_text_atomic(
            unit.path / "truth.json",
            json.dumps(
                {
                    "frame": "position_m: plant frame x east, y north (m); optical_loss = γ_design − γ of the "
                    "planted surface (collector frame, receiver on the design focal line)",
                    "collector": collector.to_dict(),
                    "scanner": {"resolution": resolution, "quality": quality},
                    "collectors": truth,
                },
                indent=1,
                allow_nan=False,
            )
            + "\n",
        )
        unit.results.update({"collectors": collectors, "loss_range": _range([t["optical_loss"] for t in truth])})
    return unit.final / FIELD_FILE


def _range(values) -> list:
    finite = [v for v in values if math.isfinite(v)]
    return [min(finite), max(finite)] if finite else []
