"""The scan campaign: stations, their true and approximate poses, and the simulated scans.

The paper's campaign (§3.1): 12 stations, one above and one below the vertex in each of the six
bays between ribs, about 5 m behind the rear surface; upper ones 3.6 m above the floor on a
scaffold, lower ones 1.6 m on a tripod. Scanner upright and level, heading arbitrary.

Frames: a station's pose is ``T_world_scan`` (scanner frame → collector/world frame). The scanner
frame has z up; the world has y up, so the pose's rotation maps scanner z to world y.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import _core
from .._validate import positive, transform_matrix
from ..errors import InputError
from ..geometry.mesh import MeshIndex, TriangleMesh
from ..geometry.transforms import make, rotation_about_axis
from ..io._common import available_memory_bytes
from .handoff import StoreHandoff
from .instrument import Scanner
from .scan import Scan, ScanTruth

#: Scanner frame → world axes for a level scanner at heading 0: x→x, y→−z, z→y (right-handed).
R_WORLD_SCAN_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def level_pose(origin_world, heading_rad: float) -> np.ndarray:
    """``T_world_scan`` of an upright, level scanner at ``origin_world`` turned by ``heading_rad``
    about the world vertical (y)."""
    R = rotation_about_axis([0.0, 1.0, 0.0], heading_rad) @ R_WORLD_SCAN_LEVEL
    return make(R, np.asarray(origin_world, dtype=np.float64))


@dataclass(frozen=True)
class PoseError:
    """How far a field crew's approximate station poses are from the truth (1σ).

    Attributes
    ----------
    translation : float
        Per-axis position error (m); the paper's manual pre-alignment: centimetres.
    heading_deg : float
        Error about the vertical (degrees).
    tilt_deg : float
        Error of the levelling about the two horizontal axes (degrees).
    """

    translation: float = 0.03
    heading_deg: float = 1.0
    tilt_deg: float = 0.1

    def perturb(self, T_world_scan: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """An approximate pose: ``T_world_scan`` turned about the world axes (heading about y, tilt
        about x and z, each a normal draw of its 1σ) and shifted by a normal draw per axis (m)."""
        dR = (
            rotation_about_axis([0, 1, 0], math.radians(self.heading_deg) * rng.standard_normal())
            @ rotation_about_axis([1, 0, 0], math.radians(self.tilt_deg) * rng.standard_normal())
            @ rotation_about_axis([0, 0, 1], math.radians(self.tilt_deg) * rng.standard_normal())
        )
        return make(dR @ T_world_scan[:3, :3], T_world_scan[:3, 3] + self.translation * rng.standard_normal(3))


@dataclass(frozen=True)
class Station:
    """One scanner set-up: its name, true pose and the approximate pose a crew would know."""

    name: str
    T_world_scan: np.ndarray
    T_world_scan_approx: np.ndarray

    @property
    def origin(self) -> np.ndarray:
        """Scanner centre in the world frame (m), true pose."""
        return self.T_world_scan[:3, 3].copy()


#: Bytes per point a simulated scan keeps until it is stored (or the campaign written): the Scan's points (24),
#: row and col (4 + 4) and intensity (4), and its truth's true point (24), part (1), triangle (8),
#: incidence (8), range (8) and flags (1). Measured: 90 B per point kept (VmRSS, 1/32, 1–3 scans).
KEPT_BYTES_PER_POINT = 86

#: Transient bytes per grid pixel (ray) while one scan is simulated on top of what is kept (the
#: core's per-ray hits and outputs, then their copies into numpy arrays). Measured 129–134 B/ray
#: (VmHWM − VmRSS, 1/32, 1–3 scans); writing a scan (PLY, E57, with truth) peaks lower.
TRANSIENT_BYTES_PER_RAY = 140

#: Former name of :data:`TRANSIENT_BYTES_PER_RAY` (kept for one release).
BYTES_PER_PIXEL = TRANSIENT_BYTES_PER_RAY


def campaign_peak_bytes(scanner: Scanner, scans: int, *, streamed: bool = False) -> int:
    """Bytes a simulated campaign of ``scans`` scans with ``scanner`` holds at its peak (each ray counted as
    a point, the worst case): every scan kept while the last one is simulated, or, ``streamed`` (each scan
    handed to a store or a writer when done, :class:`~troughscan.scanner.store.ScanStore`), two scans kept
    — the one being stored in the background (:mod:`~troughscan.scanner.handoff`) and the one just
    simulated — beside the transient buffers of the one being simulated. The scene and its index come on
    top (a few hundred MB at the default meshing); the stages after the simulation are
    :mod:`troughscan.memory`'s."""
    rays = scanner.points_per_scan
    kept = min(2, scans) if streamed else scans
    return int(kept * rays * KEPT_BYTES_PER_POINT + rays * TRANSIENT_BYTES_PER_RAY)


def check_campaign_memory(
    scanner: Scanner, scans: int, available: int | None = None, *, streamed: bool = False
) -> None:
    """Refuse, before any work, a campaign whose peak (:func:`campaign_peak_bytes`) exceeds 80 % of
    the memory available (``available`` bytes; default what the system and its cgroup leave).

    Raises
    ------
    ResourceError
        Saying what the resolution needs, what is available and the finest resolution that fits.
    """
    from ..memory import refuse_if_over

    if available is None:
        available = available_memory_bytes()
        if available is None:  # pragma: no cover - not Linux
            return
    refuse_if_over(
        lambda sc: campaign_peak_bytes(sc, scans, streamed=streamed),
        scanner,
        f"{scans} scans",
        available,
    )


@dataclass
class Campaign:
    """Stations plus the scanner used at each.

    Attributes
    ----------
    stations : list of Station
    scanner : Scanner
    """

    stations: list
    scanner: Scanner = field(default_factory=Scanner.focus3d_120s)

    @classmethod
    def paper(
        cls,
        collector,
        scanner: Scanner | None = None,
        *,
        distance_behind: float = 5.0,
        upper_height: float = 3.6,
        lower_height: float = 1.6,
        pose_error: PoseError = PoseError(),
        seed: int = 0,
    ) -> Campaign:
        """The 12 stations of the paper (§3.1).

        Stations are numbered bay by bay from z = −5 to z = +5, upper before lower: scan 1 is the
        upper station of the first bay, scan 2 the lower one (the paper's reference scan).

        Parameters
        ----------
        collector : Collector
        distance_behind : float
            Horizontal distance from the rear surface at the scanner's height to the scanner (m).
        upper_height, lower_height : float
            Scanner centre above the floor (m).
        pose_error : PoseError
            Spread of the approximate poses.
        seed : int
            Draws the headings and the approximate-pose errors.
        """
        distance_behind = positive(distance_behind, "distance_behind")
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CA7]))
        floor_y = -float(collector.vertex_height)
        ribs = sorted(collector.rib_z)
        bays = [(a + b) / 2 for a, b in zip(ribs[:-1], ribs[1:])]
        stations = []
        for z in bays:
            for level, h in (("upper", upper_height), ("lower", lower_height)):
                y = floor_y + positive(h, f"{level}_height")
                if abs(y) >= collector.aperture / 2:
                    raise InputError(f"{level}_height", "station is not behind the shell")
                x_rear = float(collector.surface_x(y)) - collector.rear_offset
                heading = rng.uniform(-math.pi, math.pi)
                T = level_pose([x_rear - distance_behind, y, z], heading)
                stations.append(Station(f"scan_{len(stations) + 1:02d}", T, pose_error.perturb(T, rng)))
        return cls(stations, scanner or Scanner.focus3d_120s())

    def __len__(self) -> int:
        return len(self.stations)

    def simulate(
        self,
        scene: TriangleMesh,
        *,
        seed: int = 0,
        corner_z: Sequence[float] = (),
        index: MeshIndex | None = None,
        progress: Callable[[int, int], None] | None = None,
        stations: Sequence[int] | None = None,
        store=None,
        truth: bool = True,
    ) -> list:
        """Scan ``scene`` from every station.

        Parameters
        ----------
        scene : TriangleMesh
            The scene in the world (collector) frame, with part labels.
        seed : int
            Same seed → bit-identical scans, for any number of threads.
        corner_z : sequence of float
            z of the rib planes where rib/shell corners produce multipath outliers.
        index : MeshIndex, optional
            A prebuilt index of ``scene`` (reused across calls).
        progress : callable(done, total), optional
        stations : sequence of int, optional
            0-based subset of stations to scan.
        store : object with ``append(scan)``, optional
            Where each scan goes as soon as it is made (a :class:`~troughscan.scanner.store.ScanStore`,
            or a writer); the scan is then dropped. ``append`` runs in one background thread while the
            next scan is simulated, one scan at a time (:class:`~troughscan.scanner.handoff.StoreHandoff`):
            at most two scans are in memory, and an exception of ``append`` is raised here. Returned.
        truth : bool
            Keep the truth of every point (:class:`~troughscan.scanner.scan.ScanTruth`); False: only the
            true pose and range offset (the per-point fields are None), which a campaign written without
            its ground truth needs — less memory and time. The points are the same either way.

        Returns
        -------
        list of Scan, or ``store``
            Points in each scanner's frame, ``T_world_scan`` set to the *approximate* pose (what a
            crew knows), ground truth (true pose included) in ``scan.truth``.
        """
        chosen = list(range(len(self.stations))) if stations is None else [int(s) for s in stations]
        check_campaign_memory(self.scanner, len(chosen), streamed=store is not None)
        index = index or scene.index()
        if index.num_triangles != scene.num_triangles:
            raise InputError("index", "was not built from this scene")
        sc = self.scanner
        native_scene = _core.ScanScene(index.native, scene.parts, sc.materials_for_core())
        grid = sc.grid_for_core()
        offsets_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x0FF5]))
        offsets = offsets_rng.uniform(-1.0, 1.0, len(self.stations)) * sc.errors.range_offset_max

        def simulated(k: int) -> Scan:
            st = self.stations[k]
            model = sc.errors.to_core(quality=sc.quality, range_offset=offsets[k], corner_z=corner_z)
            out = _core.simulate_scan(
                native_scene,
                list(st.origin),
                np.ascontiguousarray(st.T_world_scan[:3, :3]),
                grid,
                model,
                int(seed) & 0xFFFFFFFFFFFFFFFF,
                k,
                bool(truth),
            )
            truth_k = ScanTruth(
                point_world=out.true_point,
                part=None if out.triangle is None else scene.parts[out.triangle],
                triangle=out.triangle,
                incidence=out.incidence,
                range=out.true_range,
                flags=out.flags,
                T_world_scan=st.T_world_scan.copy(),
                range_offset=float(offsets[k]),
            )
            # The core's outputs hold the Scan's per-point invariants by construction (finite points,
            # int32 grid indices within the grid, float32 intensity in [0, 1]): not checked again over
            # every point of every scan; the station's pose and name are.
            if not isinstance(st.name, str) or not st.name.isprintable():
                raise InputError("stations", f"station name {st.name!r} is not one line of printable text")
            return Scan.validated(
                points=out.points,
                T_world_scan=transform_matrix(st.T_world_scan_approx, "T_world_scan_approx").copy(),
                row=out.row,
                col=out.col,
                intensity=out.intensity,
                name=st.name,
                grid_shape=tuple(int(v) for v in sc.grid_shape),
                truth=truth_k,
            )

        if store is None:
            scans = []
            for done, k in enumerate(chosen):
                scans.append(simulated(k))
                if progress is not None:
                    progress(done + 1, len(chosen))
            return scans
        # Scan k is stored in the background while scan k + 1 is simulated (no reference kept here:
        # a scan's arrays go when the store is done with it).
        with StoreHandoff(store, progress, len(chosen)) as handoff:
            for k in chosen:
                handoff.put(simulated(k))
            handoff.finish()
        return store

    def to_dict(self) -> dict:
        return {
            "stations": [
                {
                    "name": s.name,
                    "T_world_scan": s.T_world_scan.tolist(),
                    "T_world_scan_approx": s.T_world_scan_approx.tolist(),
                }
                for s in self.stations
            ],
            "scanner": self.scanner.to_dict(),
        }
