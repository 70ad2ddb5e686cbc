"""A campaign's scans spooled to disk one at a time and read back memory-mapped: the streaming flow.

A campaign at a real scanner resolution does not fit in memory as a list of scans (1/8: 78.7 M points,
1/4: 315 M; each point 36 B as a scan and 25 B more of ground truth). :class:`ScanStore` takes scans as
they are produced (:meth:`ScanStore.append` writes each one's arrays as ``.npy`` files and keeps only its
name, poses, grid shape and count) and gives them back as a sequence of :class:`~troughscan.scanner.scan.Scan`
whose arrays are read-only memory maps of those files: a stage that walks the scans one at a time
(registration's preparation, the residual targets, the merge, the truth merge) holds one scan's pages
at a time, and they leave the process when the scan object is dropped.

What is written: ``points`` (float64 xyz, scanner frame, m), ``row``/``col`` (int32), ``intensity``
(float32) and, when the store keeps truth, the truth's ``point_world`` (float64, world frame, m),
``part`` and ``flags`` (uint8) — what the known-truth comparisons read. The truth's ``triangle``,
``incidence`` and ``range`` are not kept (None in the scans read back). Coordinates stay float64.
"""

from __future__ import annotations

import errno
import shutil
import tempfile
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InputError, ResourceError
from .scan import Scan, ScanTruth

__all__ = ["STORED_BYTES_PER_POINT", "STORED_TRUTH_BYTES_PER_POINT", "ScanStore", "scan_names", "scan_point_counts"]

#: Bytes per point a stored scan's files hold: points 24, row and col 8, intensity 4.
STORED_BYTES_PER_POINT = 36
#: Bytes per point of stored truth: true point 24, part 1, flags 1.
STORED_TRUTH_BYTES_PER_POINT = 26


@dataclass(frozen=True)
class _Entry:
    """What the store keeps in memory of one scan (its arrays are on disk)."""

    name: str
    T_world_scan: np.ndarray
    grid_shape: tuple | None
    points: int
    has_grid: bool
    has_intensity: bool
    T_world_scan_true: np.ndarray | None
    range_offset: float


class ScanStore(Sequence):
    """Scans on disk, appended one at a time and read back memory-mapped (see the module notes).

    Parameters
    ----------
    directory : path-like, optional
        Where the ``.npy`` files go (created if missing); default a new temporary directory, removed by
        :meth:`close` (or on leaving a ``with`` block). A given directory is left in place.
    truth : bool
        Keep each scan's ground truth (``point_world``, ``part``, ``flags``, the true pose).

    A store is a :class:`~collections.abc.Sequence` of :class:`Scan`: ``len(store)``, ``store[k]`` and
    iteration read the scans back (a fresh Scan each time, its arrays read-only memory maps); keep a
    reference only as long as a scan is needed.
    """

    def __init__(self, directory=None, *, truth: bool = True):
        self._owned = directory is None
        self.directory = Path(tempfile.mkdtemp(prefix="troughscan-scans-") if directory is None else directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.truth = bool(truth)
        self._entries: list[_Entry] = []
        #: The background removal started by ``close(wait=False)``, if any.
        self.cleanup: threading.Thread | None = None

    # -- writing ---------------------------------------------------------------------------------
    def append(self, scan: Scan) -> None:
        """Write ``scan``'s arrays (and its truth when the store keeps it) and keep its metadata."""
        if not isinstance(scan, Scan):
            raise InputError("scan", f"expected a Scan, got {type(scan).__name__}")
        k = len(self._entries)
        self._save(k, "points", scan.points)
        gridded = scan.row is not None
        if gridded:
            self._save(k, "row", scan.row)
            self._save(k, "col", scan.col)
        if scan.intensity is not None:
            self._save(k, "intensity", scan.intensity)
        truth = scan.truth if self.truth else None
        if truth is not None:
            truth.require_points(scan.name)
            self._save(k, "true_point", truth.point_world)
            self._save(k, "part", np.asarray(truth.part, dtype=np.uint8))
            self._save(k, "flags", np.asarray(truth.flags, dtype=np.uint8))
        self._entries.append(
            _Entry(
                scan.name,
                np.array(scan.T_world_scan, dtype=np.float64),
                scan.grid_shape,
                len(scan),
                gridded,
                scan.intensity is not None,
                None if truth is None else np.array(truth.T_world_scan, dtype=np.float64),
                0.0 if truth is None else float(truth.range_offset),
            )
        )

    def _file(self, k: int, field: str) -> Path:
        return self.directory / f"scan_{k:03d}_{field}.npy"

    def _save(self, k: int, field: str, arr) -> None:
        arr = np.ascontiguousarray(arr)
        try:
            np.save(self._file(k, field), arr, allow_pickle=False)
        except OSError as exc:  # a full disk: say where and how much
            raise ResourceError(
                f"ScanStore: writing scan {k}'s {field} ({arr.nbytes / 1e6:.0f} MB) into {self.directory} "
                f"failed ({exc.strerror}); give a directory with room (TMPDIR)",
                needed_bytes=int(arr.nbytes),
            ) from None

    def _load(self, k: int, field: str) -> np.ndarray:
        path = self._file(k, field)
        try:
            # (a plain read-only ndarray view of the map: the mapping lives as long as the array)
            return np.asarray(np.load(path, mmap_mode="r", allow_pickle=False))
        except OSError as exc:
            if exc.errno == errno.ENOMEM:  # the address space (RLIMIT_AS) or the map count is exhausted
                raise ResourceError(
                    f"ScanStore: mapping scan {k}'s {field} ({path.stat().st_size / 1e6:.0f} MB) failed: "
                    "out of address space",
                    needed_bytes=int(path.stat().st_size),
                ) from None
            raise FileFormatError(path, f"cannot read the stored scan ({exc.strerror})") from None

    # -- reading ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._entries)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        n = len(self._entries)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not -n <= k < n:
            raise InputError("k", f"must be a scan index in 0..{n - 1}, got {k!r}")
        k = int(k) % n
        e = self._entries[k]
        truth = None
        if e.T_world_scan_true is not None:
            truth = ScanTruth(
                point_world=self._load(k, "true_point"),
                part=self._load(k, "part"),
                triangle=None,
                incidence=None,
                range=None,
                flags=self._load(k, "flags"),
                T_world_scan=e.T_world_scan_true.copy(),
                range_offset=e.range_offset,
            )
        # (the files are a validated Scan's arrays: read back without re-checking every point)
        return Scan.validated(
            points=self._load(k, "points"),
            T_world_scan=e.T_world_scan.copy(),
            row=self._load(k, "row") if e.has_grid else None,
            col=self._load(k, "col") if e.has_grid else None,
            intensity=self._load(k, "intensity") if e.has_intensity else None,
            name=e.name,
            grid_shape=e.grid_shape,
            truth=truth,
        )

    def __iter__(self) -> Iterator[Scan]:
        for k in range(len(self)):
            yield self[k]

    @property
    def names(self) -> list[str]:
        """Each scan's name, without reading it."""
        return [e.name for e in self._entries]

    @property
    def point_counts(self) -> list[int]:
        """Each scan's number of points, without reading it."""
        return [e.points for e in self._entries]

    @property
    def poses(self) -> list[np.ndarray]:
        """Each scan's ``T_world_scan`` (the pose it was stored with), without reading it."""
        return [e.T_world_scan.copy() for e in self._entries]

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays on disk."""
        return sum(f.stat().st_size for f in self.directory.glob("scan_*.npy"))

    # -- lifetime --------------------------------------------------------------------------------
    def close(self, *, wait: bool = True) -> None:
        """Remove the files (and the directory, when the store made it). Scans read back before keep
        their memory maps valid (the files are unlinked, not truncated).

        ``wait=False`` removes them in a background thread (:attr:`cleanup`), for a caller with more
        to do: an unlink of a file of hundreds of MB costs tens of ms on a discarding file system,
        a 1/8 campaign's ~170 files seconds. The interpreter waits for that thread before it exits."""
        files = list(self.directory.glob("scan_*.npy"))
        directory = self.directory if self._owned else None
        self._entries = []
        if wait:
            _remove(files, directory)
        else:
            self.cleanup = threading.Thread(target=_remove, args=(files, directory), name="troughscan-store-cleanup")
            self.cleanup.start()

    def __enter__(self) -> ScanStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _remove(files: list, directory: Path | None) -> None:
    """Unlink ``files``, then remove ``directory`` (when given) with whatever is left in it."""
    for f in files:
        f.unlink(missing_ok=True)
    if directory is not None:
        shutil.rmtree(directory, ignore_errors=True)


def scan_names(scans: Sequence[Scan]) -> list[str]:
    """The names of ``scans`` (a :class:`ScanStore`'s without reading its scans)."""
    return scans.names if isinstance(scans, ScanStore) else [s.name for s in scans]


def scan_point_counts(scans: Sequence[Scan]) -> list[int]:
    """The point counts of ``scans`` (a :class:`ScanStore`'s without reading its scans)."""
    return scans.point_counts if isinstance(scans, ScanStore) else [len(s) for s in scans]
