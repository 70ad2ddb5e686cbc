"""The simulated campaign end to end: collector under a load case → scene → 12 scans → files.

This is what ``troughscan simulate`` runs; the pieces live in :mod:`collector`, :mod:`loads`,
:mod:`scanner` and :mod:`campaign`. The stations are the paper's 12 unless a campaign is given:
:func:`load_stations` reads a plan's ``campaign.json`` (``troughscan plan``, :mod:`troughscan.planning`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..collector.loads import LoadCase
from ..collector.model import Collector
from ..errors import FileFormatError, InputError
from ..geometry.mesh import TriangleMesh
from ..geometry.parts import Part
from ..io._atomic import write_text_atomic
from ..io.run_folder import sha256_file
from .campaign import Campaign, PoseError, Station, check_campaign_memory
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
        collector frame, part, flags). Returns the path of ``campaign.json``. The scans are written
        one at a time (:class:`CampaignWriter`); to write them as they are simulated, pass a
        :class:`CampaignWriter` as :func:`simulate_campaign`'s ``store``.
        """
        writer = CampaignWriter(out_dir, truth=truth, format=format)
        for scan in self.scans:
            writer.append(scan)
        return writer.finish(self)


class CampaignWriter:
    """A simulated campaign's files written as its scans come: a store for :func:`simulate_campaign`
    (``store=``) or :meth:`SimulatedCampaign.write`.

    :meth:`append` writes ``scan_NN.ply`` at once (PLY; an E57 holds every scan, so those are kept until
    :meth:`finish`), :meth:`finish` writes ``reference.ply`` and ``campaign.json`` (see
    :meth:`SimulatedCampaign.write` for the contents). Frames: scanner-frame points, world = collector.

    ``record``, optional: ``record(path, sha256)`` is told the SHA-256 of each scan file as soon as it is
    written (read back while it is in the page cache; :meth:`~troughscan.io.run_folder.RunFolder.record_output`,
    so that the run's manifest need not read the file again at the end).
    """

    def __init__(self, out_dir, *, truth: bool = False, format: str = "ply", record=None):
        if format not in ("ply", "e57"):
            raise InputError("format", f"must be 'ply' or 'e57', got {format!r}")
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.truth, self.format = bool(truth), format
        self.record = record
        self.entries: list[dict] = []
        self._e57: list[Scan] = []

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def point_counts(self) -> list[int]:
        """Points of each scan written so far."""
        return [int(e["points"]) for e in self.entries]

    def append(self, scan: Scan) -> None:
        """Write ``scan`` (PLY) or keep it for the E57, and record its ``campaign.json`` entry."""
        from ..io.scans import write_scans

        export = _export_scan(scan, self.truth)
        k = len(self.entries)
        entry = {
            "file": "scans.e57" if self.format == "e57" else f"{export.name}.ply",
            "T_world_scan": scan.truth.T_world_scan.tolist(),
            "T_world_scan_approx": export.T_world_scan.tolist(),
            "points": len(export),
            "range_offset_m": scan.truth.range_offset,
        }
        if self.format == "e57":
            entry["scan_index"] = k
            self._e57.append(export)
        else:
            path = self.out / entry["file"]
            write_scans(path, export)
            if self.record is not None:
                self.record(path, sha256_file(path))
        self.entries.append(entry)

    def finish(self, sim: SimulatedCampaign) -> Path:
        """Write the E57 (if that is the format), ``reference.ply`` and ``campaign.json`` of ``sim``;
        returns the path of ``campaign.json``."""
        from ..io.scans import write_scans

        if self._e57:
            write_scans(self.out / "scans.e57", self._e57)
            self._e57 = []
        sim.reference.save(self.out / "reference.ply")
        doc = {
            "scans": self.entries,
            "collector": sim.collector.to_dict(),
            "scanner": sim.campaign.scanner.to_dict(),
            "load": sim.load.to_dict(),
            "seed": int(sim.seed),
            "reference": "reference.ply",
            "frame": "collector: x optical axis (vertex to focus), y up, z along; metres",
        }
        path = self.out / "campaign.json"
        write_text_atomic(path, json.dumps(doc, indent=1))
        return path


def _export_scan(scan: Scan, truth: bool) -> Scan:
    """The scan as a scanner exports it (no truth object), with truth as extra properties if asked."""
    extra = {}
    if truth and scan.truth is not None:
        tp = scan.truth.require_points(scan.name).point_world
        extra = {
            "true_x": tp[:, 0],
            "true_y": tp[:, 1],
            "true_z": tp[:, 2],
            "part": scan.truth.part.astype(np.uint8),
            "flags": scan.truth.flags.astype(np.uint8),
        }
    # (the fields of a validated scan and its truth's: the writer validates the result again)
    return Scan.validated(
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


def load_stations(path, *, scanner: Scanner | None = None, seed: int = 0, pose_error: PoseError | None = None):
    """The stations of a plan's ``campaign.json`` (``{"stations": [{"name", "T_world_scan"}, ...],
    "collector": {...}}``, as ``troughscan plan`` writes it) as a :class:`Campaign` and its collector.

    The planned poses are the true ones; the approximate poses a crew would know are drawn by
    ``pose_error`` (default :class:`PoseError`) with ``seed``, as :meth:`Campaign.paper` draws its
    own, unless an entry gives ``T_world_scan_approx``. ``scanner`` (default the file's, else the
    Focus3D 120S) scans at every station.

    Returns
    -------
    campaign : Campaign
    collector : Collector or None
        The file's collector, when it has one.

    Raises
    ------
    FileFormatError
        The file is missing, not JSON, or an entry is malformed (naming it).
    """
    from ..io.campaign_files import pose_from_json

    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise FileFormatError(path, f"cannot read the stations' JSON ({exc})") from None
    entries = doc.get("stations") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not entries:
        raise FileFormatError(path, 'stations: expected a non-empty list [{"name", "T_world_scan"}, ...]')
    collector = None
    try:
        if "collector" in doc:
            collector = Collector.from_dict(doc["collector"])
        if scanner is None and isinstance(doc.get("scanner"), dict):
            scanner = Scanner.from_dict(doc["scanner"])
    except (InputError, TypeError, ValueError, KeyError) as exc:
        raise FileFormatError(path, f"collector or scanner: {exc}") from None
    pose_error = pose_error or PoseError()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CA7]))
    stations = []
    for k, e in enumerate(entries):
        if not isinstance(e, dict) or "T_world_scan" not in e:
            raise FileFormatError(path, f"stations[{k}]: expected an object with 'T_world_scan'")
        T = pose_from_json(path, e["T_world_scan"], f"stations[{k}].T_world_scan")
        approx = pose_error.perturb(T, rng)
        if "T_world_scan_approx" in e:
            approx = pose_from_json(path, e["T_world_scan_approx"], f"stations[{k}].T_world_scan_approx")
        name = e.get("name", f"scan_{k + 1:02d}")
        if not isinstance(name, str) or not name.strip():
            raise FileFormatError(path, f"stations[{k}].name: expected a non-empty string, got {name!r}")
        stations.append(Station(name, T, approx))
    return Campaign(stations, scanner or Scanner.focus3d_120s()), collector


def simulate_campaign(
    collector: Collector | None = None,
    *,
    load: str | LoadCase = "gravity",
    scanner: Scanner | None = None,
    seed: int = 0,
    resolution=None,
    progress=None,
    stations=None,
    store=None,
    campaign: Campaign | None = None,
    truth: bool = True,
) -> SimulatedCampaign:
    """Simulate the paper's 12-station campaign of ``collector`` under ``load`` (or ``campaign``'s stations).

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
    store : object with ``append(scan)``, optional
        Where each scan goes as soon as it is simulated (a :class:`CampaignWriter` writing the files, a
        :class:`~troughscan.scanner.store.ScanStore`), in the background while the next is simulated: at
        most two scans in memory (:class:`~troughscan.scanner.campaign.Campaign.simulate`). It becomes the
        result's ``scans``.
    campaign : Campaign, optional
        The stations to scan from instead of the paper's (e.g. a plan's, :func:`load_stations`);
        ``scanner``, when given, replaces its scanner.
    truth : bool
        Keep the truth of every point (default); False keeps only each scan's true pose and range offset
        (:class:`~troughscan.scanner.scan.ScanTruth`'s per-point fields None): for a campaign written
        without its ground truth. The points are the same either way.

    Raises
    ------
    ResourceError
        Before any work, when the campaign would not fit in memory
        (:func:`~troughscan.scanner.campaign.check_campaign_memory`).
    """
    collector = collector or Collector.paper_prototype()
    lc = load_case(load) if isinstance(load, str) else load
    # Refuse before meshing what cannot fit: the paper's campaign is two stations per bay.
    if campaign is not None:
        scanner = scanner or campaign.scanner
        campaign = Campaign(list(campaign.stations), scanner)
    scanner = scanner or Scanner.focus3d_120s()
    n_paper = 2 * (len(collector.rib_z) - 1) if campaign is None else len(campaign)
    n_scans = n_paper if stations is None else len(stations)
    check_campaign_memory(scanner, n_scans, streamed=store is not None)
    scene = collector.mesh(resolution=resolution, load=lc)
    reference = oriented_reference(scene.select(Part.structure()))
    if campaign is None:
        campaign = Campaign.paper(collector, scanner, seed=seed)
    scans = campaign.simulate(
        scene, seed=seed, corner_z=collector.rib_z, progress=progress, stations=stations, store=store, truth=truth
    )
    return SimulatedCampaign(collector, lc, scene, reference, campaign, scans, seed)
