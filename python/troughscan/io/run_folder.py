"""A run folder as a unit: complete with its manifest, or visibly not there.

Every ``troughscan`` command that writes a folder writes it through :class:`RunFolder`:

- the files go into a temporary sibling ``.<name>.partial-<pid>`` that is renamed into place
  only when the run is complete, with ``manifest.json`` written last, inside, before the rename —
  a killed run leaves only that ``.partial`` sibling, never old and new files under one manifest;
- before any work, the output is refused when it is an existing file, when an input of the run
  lies in it (``inspect reg/merged.ply --out reg``: its files would be replaced; a subfolder such
  as ``--out reg/insp`` is fine), when it holds another run's files (unless ``overwrite``, which
  replaces a troughscan run folder, or fills an empty folder, and never a folder with files
  troughscan did not write) and while another run is writing it (a lock beside it, released by
  the kernel when its holder dies): two runs into one folder, the second is refused, not merged;
- with ``overwrite``, the old folder stays whole until the new one is complete, then the two are
  swapped and the old one deleted.

The manifest (``manifest.json``, UTF-8 JSON, keys in this order) records the run: ``format``
(:data:`FORMAT`), ``troughscan`` (version), ``command``, ``argv``, ``options`` (every parsed
option), ``inputs`` (path as given, resolved path, bytes, SHA-256), ``outputs`` (path relative to
the folder, bytes, SHA-256), ``started``/``finished`` (ISO 8601 UTC), ``machine``, ``versions``
and ``results`` (the headline numbers the next stage reads, e.g. ``uncertainty_mm``).

A multi-stage command writes one unit with a subfolder per stage, each a run folder of its own
(:meth:`RunFolder.stage`), so that each stage's folder can be read (and re-run) alone.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import platform
import shutil
import socket
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone
from pathlib import Path

from ..errors import FileFormatError, InputError
from ._atomic import write_text_atomic

__all__ = [
    "FORMAT",
    "MANIFEST",
    "RunFolder",
    "StageFolder",
    "check_output_file",
    "jsonable",
    "file_reading",
    "file_record",
    "is_run_folder",
    "read_manifest",
    "same_file",
    "sha256_file",
    "verify_inputs",
    "verify_outputs",
]

#: The manifest's ``format`` value.
FORMAT = "troughscan-run/1"
#: The manifest's file name inside a run folder.
MANIFEST = "manifest.json"
#: Distributions whose version the manifest records (``null`` when not installed).
VERSIONED = ("numpy", "scipy", "matplotlib", "pillow", "pye57", "laspy", "meshio")

_CHUNK = 1 << 20


def sha256_file(path) -> str:
    """The SHA-256 of the file at ``path`` as 64 hex digits (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def file_record(path) -> dict:
    """The manifest's record of an input file: ``{"path": as given, "resolved": absolute path,
    "bytes": size, "sha256": hex}``. An absent file is a :class:`FileFormatError`."""
    p = Path(path)
    if not p.is_file():
        raise FileFormatError(path, "no such file" if not p.exists() else "not a regular file")
    return {"path": str(path), "resolved": str(p.resolve()), "bytes": p.stat().st_size, "sha256": sha256_file(p)}


def read_manifest(folder) -> dict:
    """The manifest of run folder ``folder`` as a dict.

    Raises :class:`FileFormatError` when ``folder/manifest.json`` is absent, is not JSON, or is not
    a troughscan run manifest (its ``format`` is not :data:`FORMAT`).
    """
    path = Path(folder) / MANIFEST
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileFormatError(path, "no manifest: not a troughscan run folder (or written before manifests)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(path, f"cannot read the manifest ({exc})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(path, f"corrupt manifest: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FileFormatError(path, f"not a troughscan run manifest (format {got!r}, expected {FORMAT!r})")
    for key, kind in (("outputs", list), ("inputs", list), ("results", dict), ("options", dict)):
        if not isinstance(doc.get(key), kind):
            raise FileFormatError(path, f"corrupt manifest: {key!r} must be a JSON {kind.__name__}")
    return doc


def is_run_folder(folder) -> bool:
    """True when ``folder`` holds a readable troughscan run manifest."""
    try:
        read_manifest(folder)
    except FileFormatError:
        return False
    return True


def file_reading(path) -> list[int]:
    """``[bytes, mtime_ns]`` of the file at ``path`` (``os.stat``; an :class:`OSError` when it cannot be read)."""
    st = Path(path).stat()
    return [st.st_size, st.st_mtime_ns]


def same_file(path, size, sha256, *, trusted=None) -> dict | None:
    """Whether the file at ``path`` still holds ``size`` bytes with SHA-256 ``sha256``.

    The file is hashed only when its :func:`file_reading` differs from ``trusted`` — ``[bytes,
    mtime_ns, sha256]`` as read just before the content with that SHA-256 was hashed or written (a
    stat cache such as a field's ``.<id>.stat.json``; ``None``: always hashed). Returns ``None`` when
    the file is missing, unreadable or different, else ``{"reading": [bytes, mtime_ns, sha256,
    read_ns], "hashed": bool}`` with the reading taken before the hash (``read_ns``: ``time.time_ns()``
    then), which is what a stat cache may record."""
    path, t = Path(path), time.time_ns()
    try:
        st = file_reading(path)
        if st[0] != size:
            return None
        hashed = trusted != [*st, sha256]
        if hashed and sha256_file(path) != sha256:
            return None
    except OSError:
        return None
    return {"reading": [*st, sha256, t], "hashed": hashed}


def verify_outputs(folder, *, trusted=None, readings=None) -> dict:
    """Check that ``folder`` holds no file its manifest does not list, and every output it lists
    against the file (size and SHA-256, :func:`same_file`); return the manifest. A difference is a
    :class:`FileFormatError` naming the file.

    ``trusted``: ``{relative path: [bytes, mtime_ns, sha256]}`` of outputs whose size and modification
    time, when equal, stand for their content (not hashed again); ``readings``: a dict that receives
    each output's :func:`same_file` result by relative path."""
    folder = Path(folder)
    doc = read_manifest(folder)
    listed = {rec["path"] for rec in doc["outputs"]}
    extra = sorted(set(_relative_files(folder)) - listed - {MANIFEST})
    if extra:
        raise FileFormatError(folder / extra[0], f"not in the manifest ({len(extra)} such file(s))")
    for rec in doc["outputs"]:
        p = folder / rec["path"]
        if not p.is_file():
            raise FileFormatError(p, "listed in the manifest but missing")
        got = same_file(p, rec["bytes"], rec["sha256"], trusted=(trusted or {}).get(rec["path"]))
        if got is None:
            raise FileFormatError(p, "differs from the manifest (size or SHA-256)")
        if readings is not None:
            readings[rec["path"]] = got
    return doc


def verify_inputs(doc, *, trusted=None, readings=None) -> None:
    """Check every input a run's manifest ``doc`` lists against its file at the resolved path (size and
    SHA-256, :func:`same_file`): an input missing or changed since the run is a :class:`FileFormatError`
    naming it. ``trusted`` and ``readings`` as in :func:`verify_outputs`, keyed by resolved path."""
    for rec in doc["inputs"]:
        path = rec.get("resolved", "")
        got = same_file(path, rec.get("bytes"), rec.get("sha256"), trusted=(trusted or {}).get(path))
        if got is None:
            raise FileFormatError(
                path or rec.get("path", "?"), "input missing or changed since the run (size or SHA-256)"
            )
        if readings is not None:
            readings[path] = got


def check_output_file(out, inputs=()) -> Path:
    """Refuse, before any work, a single-file output (e.g. ``report --out F.html``) that would
    replace an input or break a run folder; return ``out`` as a path.

    ``inputs`` are the run's input files and folders. Refused: ``out`` an existing folder; ``out``
    one of the input files, or an existing file inside an input folder (the run reads it); ``out``
    inside a troughscan run folder (a unit whose manifest would no longer list its files).
    """
    out_p = Path(out)
    if out_p.is_dir():
        raise InputError("out", f"{out} is an existing folder; name the file to write")
    target = _resolve(out_p)
    for inp in inputs:
        r = _resolve(Path(inp))
        if r == target:
            raise InputError("out", f"{out} is an input of this run; refusing to overwrite it")
        if out_p.exists() and r in target.parents:
            raise InputError("out", f"{out} is a file of the input folder {inp}; refusing to overwrite it")
    for parent in target.parents:
        if (parent / MANIFEST).is_file() and is_run_folder(parent):
            raise InputError("out", f"{out} would land inside the run folder {parent}; write it elsewhere")
    return out_p


def _resolve(p: Path) -> Path:
    """``p`` absolute with symbolic links resolved (as far as they exist)."""
    return Path(os.path.realpath(p))


def _relative_files(folder: Path) -> list[str]:
    """Every regular file under ``folder`` as a POSIX path relative to it, sorted."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def jsonable(value):
    """``value`` as strict JSON: tuples as lists, paths as strings, numpy scalars as Python numbers and
    arrays as (nested) lists, NaN and infinities as ``null``, anything else as its ``str``."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist") and not isinstance(value, (bool, int, float, str)):  # numpy scalar or array
        value = value.tolist()
        if isinstance(value, list):
            return jsonable(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _machine() -> dict:
    return {
        "hostname": socket.gethostname(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
    }


class _Unit:
    """What a run folder and a stage folder share: the record of inputs and results, the manifest."""

    def __init__(self, *, command: str, argv=None, options=None, inputs=()):
        self.command = str(command)
        self.argv = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
        self.options = jsonable(dict(options or {}))
        #: Headline numbers for the manifest's ``results`` (set by the command).
        self.results: dict = {}
        self._inputs: dict[str, dict] = {}
        self._pending = [Path(p) for p in inputs]
        # relative path → [bytes, mtime_ns, sha256] of outputs whose writer gave their digest
        self._written: dict[str, list] = {}
        self.started = _now()

    @property
    def inputs(self) -> list[dict]:
        """The inputs recorded so far (manifest records)."""
        return list(self._inputs.values())

    def _record_input(self, path) -> None:
        rec = file_record(path)
        self._inputs.setdefault(rec["resolved"], rec)

    def record_output(self, path, sha256: str) -> None:
        """Record the SHA-256 (hex) of the output file ``path`` (in :attr:`path`) as its writer computed it
        right after writing it: the manifest takes it instead of reading the file again, unless the file's
        size or modification time (:func:`file_reading`, read now) has changed by then. Safe to call from
        a writer thread."""
        p = Path(path)
        rel = _resolve(p).relative_to(_resolve(self.path)).as_posix()
        self._written[rel] = [*file_reading(p), str(sha256)]

    def _digest(self, folder: Path, rel: str) -> str:
        """The SHA-256 of output ``rel``: its writer's (:meth:`record_output`) if the file is as it was then."""
        known = self._written.get(rel)
        if known is not None and file_reading(folder / rel) == known[:2]:
            return known[2]
        return sha256_file(folder / rel)

    def _write_manifest(self, folder: Path) -> dict:
        from .. import __version__

        for p in self._pending:
            self._record_input(p)
        self._pending = []
        rels = [rel for rel in _relative_files(folder) if rel != MANIFEST]
        # hashlib releases the GIL on large blocks: the files are hashed on every core, in order.
        with ThreadPoolExecutor(max_workers=max(1, min(len(rels), os.cpu_count() or 1))) as pool:
            digests = list(pool.map(lambda rel: self._digest(folder, rel), rels))
        outputs = [
            {"path": rel, "bytes": (folder / rel).stat().st_size, "sha256": digest}
            for rel, digest in zip(rels, digests)
        ]
        doc = {
            "format": FORMAT,
            "troughscan": __version__,
            "command": self.command,
            "argv": self.argv,
            "options": self.options,
            "inputs": self.inputs,
            "outputs": outputs,
            "started": self.started,
            "finished": _now(),
            "machine": _machine(),
            "versions": _versions(),
            "results": jsonable(self.results),
        }
        _write_manifest(folder / MANIFEST, doc)
        return doc


def _write_manifest(path: Path, doc: dict) -> None:
    """Write the manifest (strict JSON, atomically): the last file of a run."""
    write_text_atomic(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")


class RunFolder(_Unit):
    """The output folder of one run, written as a unit (see the module doc).

    Parameters
    ----------
    out : str or Path
        The folder to produce (``--out``).
    command : str
        The subcommand, e.g. ``"inspect"``.
    argv : sequence of str, optional
        The command line (default ``sys.argv[1:]``).
    options : dict, optional
        Every parsed option (made JSON-able: tuples as lists, paths as strings).
    inputs : sequence of path, optional
        The files the run reads, known before it starts; checked on entry (none may lie in
        ``out``) and hashed into the manifest. More can be added with :meth:`add_input`.
    overwrite : bool
        Replace an existing run folder (or fill an empty folder) at ``out``.

    Use as a context manager; write the files into :attr:`path`, set :attr:`results`::

        with RunFolder("insp", command="inspect", options=opts, inputs=[cloud, mesh]) as run:
            write_points_ply(run.path / "aligned.ply", ...)
            run.results["mean_deviation_mm"] = stats.mean_mm
        # now insp/ holds aligned.ply and manifest.json; on an exception, nothing changed

    Raises :class:`~troughscan.errors.InputError` (argument ``out``) for a refused output, and
    ``OSError`` when the folder cannot be written (read-only, full disk).
    """

    def __init__(self, out, *, command: str, argv=None, options=None, inputs=(), overwrite: bool = False):
        super().__init__(command=command, argv=argv, options=options, inputs=inputs)
        self.final = Path(out)
        self.overwrite = bool(overwrite)
        self.path: Path = self.final.parent / f".{self.final.name}.partial-{os.getpid()}"
        self._lock_fd: int | None = None
        self._lock_path = self.final.parent / f".{self.final.name}.lock"
        self.manifest: dict | None = None
        self._check_out_name()
        for p in self._pending:
            self._check_input(p)

    # -- checks before any work ------------------------------------------------------------
    def _check_out_name(self) -> None:
        if self.final.name in ("", ".", ".."):
            raise InputError("out", f"{str(self.final)!r} does not name a folder")
        if self.final.exists() and not self.final.is_dir():
            raise InputError("out", f"{self.final} is an existing file, not a folder; choose another --out")

    def _check_input(self, path) -> None:
        """Refuse an input that does not exist (:class:`FileFormatError`), or that lies in the output
        folder: renaming the new folder into place would replace it (``--out`` naming an input's own
        folder; a subfolder is fine)."""
        if not Path(path).exists():
            raise FileFormatError(path, "no such file")
        r, target = _resolve(Path(path)), _resolve(self.final)
        if r == target:
            raise InputError("out", f"{self.final} is an input of this run ({path}); choose another --out")
        if target in r.parents:
            raise InputError(
                "out",
                f"{self.final} holds the input {path}, which this run would replace; "
                "choose another --out (a subfolder is fine)",
            )

    def add_input(self, path) -> Path:
        """Record one more input file (checked against the output folder at once, hashed into
        the manifest when the run completes); returns it as a path."""
        self._check_input(path)
        self._pending.append(Path(path))
        return Path(path)

    def _check_out_state(self) -> None:
        """Refuse an output folder that holds another run's files, unless ``overwrite`` (then only
        a run folder, whose every file its manifest lists, or an empty folder)."""
        if not self.final.exists():
            return
        self._check_out_name()
        files = _relative_files(self.final)
        if not files and not any(self.final.iterdir()):
            return
        try:
            doc = read_manifest(self.final)
        except FileFormatError:
            doc = None
        if doc is None:
            raise InputError(
                "out",
                f"{self.final} holds {len(files)} file(s) that are not a troughscan run (no manifest.json); "
                "choose another --out (--overwrite clears only troughscan run folders)",
            )
        if not self.overwrite:
            raise InputError(
                "out",
                f"{self.final} holds the files of an earlier `troughscan {doc.get('command')}` run "
                f"(finished {doc.get('finished')}); pass --overwrite to replace it, or choose another --out",
            )
        listed = {rec.get("path") for rec in doc["outputs"]} | {MANIFEST}
        foreign = [f for f in files if f not in listed]
        if foreign:
            raise InputError(
                "out",
                f"{self.final} is a run folder but also holds {len(foreign)} file(s) no run wrote "
                f"(e.g. {foreign[0]}); refusing to clear it, even with --overwrite",
            )

    # -- the lock ---------------------------------------------------------------------------
    def _acquire_lock(self) -> None:
        """Hold an exclusive lock on ``.<name>.lock`` beside the folder for the whole run.

        The kernel drops it when the process dies, so a killed run never blocks the next one.
        The holder unlinks the file when done; the inode check makes a run that opened the old
        file retry on the new one.
        """
        while True:
            fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = ""
                with contextlib.suppress(OSError, ValueError):
                    holder = f" (pid {int(os.pread(fd, 32, 0).decode().strip())})"
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EACCES, errno.EAGAIN):
                    raise InputError(
                        "out",
                        f"another troughscan run{holder} is writing {self.final}; wait for it or choose another --out",
                    ) from None
                raise
            try:
                same = os.fstat(fd).st_ino == os.stat(self._lock_path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                self._lock_fd = fd
                return
            os.close(fd)

    def _release_lock(self) -> None:
        if self._lock_fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self._lock_path)
        os.close(self._lock_fd)
        self._lock_fd = None

    # -- the unit -----------------------------------------------------------------------------
    def __enter__(self) -> RunFolder:
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self._acquire_lock()
        try:
            self._check_out_state()
            # With the lock held no other run writes here: a .partial sibling is a killed run's.
            for stale in self.final.parent.glob(f".{self.final.name}.partial-*"):
                shutil.rmtree(stale, ignore_errors=True)
            self.path.mkdir()
        except BaseException:
            self._release_lock()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._commit()
            else:
                shutil.rmtree(self.path, ignore_errors=True)
        finally:
            self._release_lock()

    def _commit(self) -> None:
        """Write the manifest last, then put the folder in place (swapping out an old one)."""
        try:
            self.manifest = self._write_manifest(self.path)
            if self.final.exists() and any(self.final.iterdir()):
                old = self.final.parent / f".{self.final.name}.old-{os.getpid()}"
                os.rename(self.final, old)
                os.rename(self.path, self.final)
                shutil.rmtree(old, ignore_errors=True)
            else:
                # rename(2) replaces an empty directory in one step.
                os.rename(self.path, self.final)
        except BaseException:
            shutil.rmtree(self.path, ignore_errors=True)
            raise

    def stage(self, name: str, *, command: str, argv=None, options=None, inputs=()) -> StageFolder:
        """A stage subfolder ``name`` of this unit with its own manifest (a context manager).

        Inputs inside this unit (an earlier stage's outputs) are recorded relative to the unit's
        final folder, so a stage manifest never names the temporary ``.partial`` path.
        """
        return StageFolder(self, name, command=command, argv=argv, options=options, inputs=inputs)


class StageFolder(_Unit):
    """One stage of a multi-stage :class:`RunFolder`: a subfolder written by one stage, whose own
    manifest (written when the ``with`` block ends without an exception) lists its files only.
    A failed stage fails the whole unit (nothing is put in place)."""

    def __init__(self, unit: RunFolder, name: str, *, command: str, argv=None, options=None, inputs=()):
        super().__init__(command=command, argv=unit.argv if argv is None else argv, options=options, inputs=inputs)
        if not name or Path(name).name != name or name in (".", ".."):
            raise InputError("name", f"a stage is one folder name, got {name!r}")
        self.unit = unit
        self.path = unit.path / name
        self.final = unit.final / name
        for p in self._pending:
            if not _inside(p, unit.path):
                unit._check_input(p)

    def add_input(self, path) -> Path:
        """Record one more input file of this stage; returns it as a path."""
        if not _inside(path, self.unit.path):
            self.unit._check_input(path)
        self._pending.append(Path(path))
        return Path(path)

    def _record_input(self, path) -> None:
        rec = file_record(path)
        if _inside(path, self.unit.path):
            rel = _resolve(Path(path)).relative_to(_resolve(self.unit.path))
            rec["path"] = str(Path(self.unit.final) / rel)
            rec["resolved"] = str(_resolve(self.unit.final) / rel)
        self._inputs.setdefault(rec["resolved"], rec)

    def __enter__(self) -> StageFolder:
        self.path.mkdir(parents=True, exist_ok=False)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.manifest = self._write_manifest(self.path)


def _inside(path, folder: Path) -> bool:
    r, f = _resolve(Path(path)), _resolve(folder)
    return r == f or f in r.parents
