"""The simulated campaign end to end: collector under a load case → scene → 12 scans → files.

This is what ``troughscan simulate`` runs; the pieces live in :mod:`collector`, :mod:`loads`,
:mod:`scanner` and :mod:`campaign`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..collector.loads import LoadCase
from ..collector.model import Collector
from ..errors import InputError
from ..geometry.mesh import TriangleMesh
from ..geometry.parts import Part
from ..io._atomic import write_text_atomic
from .campaign import Campaign, check_campaign_memory
from .instrument import Scanner
from .scan import Scan

LOAD_CASES = ("gravity", "torsion")


def load_case(name: str) -> LoadCase:
    """The paper's load cases by name: ``gravity`` or ``torsion`` (gravity + torsion)."""
    if name == "gravity":
        return LoadCase.gravity()
    if name == "torsion":
        return LoadCase.gravity_torsion()
    raise InputError("load", f"must be one of {LOAD_CASES}, got {name!r}")


@dataclass
class SimulatedCampaign:
    """Everything one simulated campaign produced.

    Attributes
    ----------
    collector : Collector
    load : LoadCase
    scene : TriangleMesh
        The scanned scene (loaded structure + room), collector frame.
    reference : TriangleMesh
        The reference model of the load case: the loaded structure without the room.
    campaign : Campaign
    scans : list of Scan
    seed : int
    """

    collector: Collector
    load: LoadCase
    scene: TriangleMesh
    reference: TriangleMesh
    campaign: Campaign
    scans: list
    seed: int

    def write(self, out_dir, *, truth: bool = False, format: str = "ply") -> Path:
        """Write the scans, ``reference.ply`` and ``campaign.json`` into ``out_dir``.

        ``format="ply"``: one binary PLY per scan (``scan_NN.ply``: float64 x, y, z in the scanner
        frame, row, col, intensity; the approximate pose in a header comment). ``format="e57"``:
        one ``scans.e57`` with a scan per station, its approximate pose in the header, as a
        scanner exports. ``truth=True`` adds per-point truth properties (true_x/y/z in the
        collector frame, part, flags). Returns the path of ``campaign.json``.
        """
        from ..io.scans import write_scans

        if format not in ("ply", "e57"):
            raise InputError("format", f"must be 'ply' or 'e57', got {format!r}")
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        export = [_export_scan(s, truth) for s in self.scans]
        entries = []
        if format == "e57":
            write_scans(out / "scans.e57", export)
        for k, scan in enumerate(export):
            fname = "scans.e57" if format == "e57" else f"{scan.name}.ply"
            if format == "ply":
                write_scans(out / fname, scan)
            entry = {
                "file": fname,
                "T_world_scan": self.scans[k].truth.T_world_scan.tolist(),
                "T_world_scan_approx": scan.T_world_scan.tolist(),
                "points": len(scan),
                "range_offset_m": self.scans[k].truth.range_offset,
            }
            if format == "e57":
                entry["scan_index"] = k
            entries.append(entry)
        self.reference.save(out / "reference.ply")
        doc = {
            "scans": entries,
            "collector": self.collector.to_dict(),
            "scanner": self.campaign.scanner.to_dict(),
            "load": self.load.to_dict(),
            "seed": int(self.seed),
            "reference": "reference.ply",
            "frame": "collector: x optical axis (vertex to focus), y up, z along; metres",
        }
        path = out / "campaign.json"
        write_text_atomic(path, json.dumps(doc, indent=1))
        return path


def _export_scan(scan: Scan, truth: bool) -> Scan:
    """The scan as a scanner exports it (no truth object), with truth as extra properties if asked."""
    extra = {}
    if truth and scan.truth is not None:
        tp = scan.truth.point_world
        extra = {
            "true_x": tp[:, 0],
            "true_y": tp[:, 1],
            "true_z": tp[:, 2],
            "part": scan.truth.part.astype(np.uint8),
            "flags": scan.truth.flags.astype(np.uint8),
        }
    return Scan(
        points=scan.points,
        T_world_scan=scan.T_world_scan,
        row=scan.row,
        col=scan.col,
        intensity=scan.intensity,
        name=scan.name,
        grid_shape=scan.grid_shape,
        extra=extra,
    )


def oriented_reference(structure: TriangleMesh) -> TriangleMesh:
    """The loaded structure with its normals the way the inspection reads them: the scanned rear
    face's toward the focus (+x), so a positive deviation lies on the focus side.

    The structure is one closed, consistently oriented surface whose meshing points the normals
    outward (the rear face's toward the scanners, −x); reversing every triangle keeps it consistent
    and makes the rear face's area-weighted mean normal +x. Then
    :func:`~troughscan.inspection.reference.prepare_reference` has nothing to reverse when it reads
    the written ``reference.ply`` back (it used to reverse every scanned triangle, with a warning).
    """
    rear = structure.parts == int(Part.REAR)
    if not rear.any():
        return structure
    mean_nx = float((structure.face_normals()[rear, 0] * structure.areas()[rear]).sum())
    if mean_nx >= 0.0:
        return structure
    return TriangleMesh(structure.vertices, structure.triangles[:, [0, 2, 1]], structure.parts)


def simulate_campaign(
    collector: Collector | None = None,
    *,
    load: str | LoadCase = "gravity",
    scanner: Scanner | None = None,
    seed: int = 0,
    resolution=None,
    progress=None,
    stations=None,
) -> SimulatedCampaign:
    """Simulate the paper's 12-station campaign of ``collector`` under ``load``.

    Parameters
    ----------
    collector : Collector, optional
        Default :meth:`Collector.paper_prototype`.
    load : "gravity" | "torsion" | LoadCase
    scanner : Scanner, optional
        Default Focus3D 120S at 1/8, quality 4, ±45°.
    seed : int
        Fixes station headings, approximate poses and every measurement error.
    resolution : mesh resolution (see :meth:`Collector.mesh`).
    progress : callable(done, total), optional
    stations : 0-based subset of stations, optional

    Raises
    ------
    ResourceError
        Before any work, when the campaign would not fit in memory
        (:func:`~troughscan.scanner.campaign.check_campaign_memory`).
    """
    collector = collector or Collector.paper_prototype()
    lc = load_case(load) if isinstance(load, str) else load
    # Refuse before meshing what cannot fit: the paper's campaign is two stations per bay.
    scanner = scanner or Scanner.focus3d_120s()
    check_campaign_memory(scanner, 2 * (len(collector.rib_z) - 1) if stations is None else len(stations))
    scene = collector.mesh(resolution=resolution, load=lc)
    reference = oriented_reference(scene.select(Part.structure()))
    campaign = Campaign.paper(collector, scanner, seed=seed)
    scans = campaign.simulate(scene, seed=seed, corner_z=collector.rib_z, progress=progress, stations=stations)
    return SimulatedCampaign(collector, lc, scene, reference, campaign, scans, seed)
