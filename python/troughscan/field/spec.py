"""A solar field's survey as input: which collectors, where they stand, what was scanned.

``FIELD`` is a TOML file (or a folder holding ``FIELD.toml``, or a folder of campaign folders)::

    name = "Plant A, loop 12"          # optional
    [options]                          # `troughscan run` options for every collector (optional)
    rays = 200000
    samples = 8

    [[collector]]
    id = "SCA-012-03"                  # unique: the collector's folder name in the results
    position = [120.0, -35.5]          # m, plant frame: x east, y north (optional)
    scans = "SCA-012-03/campaign.json" # a campaign JSON or one E57 holding every station
    reference = "model/trough.inp"     # the reference model (`run --reference`)
    displacement = "model/U.csv"       # optional (`run --displacement`)
    options = { gate = "15cm" }        # this collector's own `troughscan run` options (optional)

Paths are relative to the TOML's folder. An option is any option of ``troughscan run`` by its long
name (``receiver-diameter`` or ``receiver_diameter``), with the value it takes on the command line
(``"15cm"``, ``1e6``, ``true`` for a flag, a list for ``z``); it is checked by ``run``'s own parser
when the field is read, before any work. A folder without ``FIELD.toml``: each subfolder holding a
``campaign.json`` is a collector, its id the subfolder's name, its reference the campaign's
``reference`` entry (``reference.ply`` beside it, as ``troughscan simulate`` writes), its position
the campaign's ``field_position_m`` when it has one.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import tomllib

from ..errors import FileFormatError, InputError

__all__ = ["FIELD_FILE", "CollectorSpec", "FieldSpec", "load_field", "run_arguments"]

#: The field file's name inside a field folder.
FIELD_FILE = "FIELD.toml"

#: Keys of the top level, and of one ``[[collector]]``.
_TOP_KEYS = {"name", "options", "collector"}
_COLLECTOR_KEYS = {"id", "position", "scans", "reference", "displacement", "options"}
#: ``run`` options a field sets itself (per collector, or for the folder it writes).
_RESERVED = {"scans", "reference", "displacement", "out", "overwrite", "quiet", "debug", "command", "func"}
#: A collector id is a folder name: letters, digits, ``._-``, not starting with a dot.
_ID = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}$")


@dataclass(frozen=True)
class CollectorSpec:
    """One collector of the field.

    Attributes
    ----------
    id : str
        Unique in the field; the name of its results folder.
    position_m : (float, float) or None
        Position in the plant frame (m): x east, y north; None when not given.
    scans : Path
        Its campaign JSON or multi-scan E57.
    reference : Path
        Its reference model.
    displacement : str or None
        Its FE displacement (a file, or a VTU point-data field name), as ``run --displacement``.
    options : dict
        Its ``troughscan run`` options (the field's ``[options]`` with its own over them), by the
        option's destination name (``receiver_diameter``).
    """

    id: str
    position_m: tuple[float, float] | None
    scans: Path
    reference: Path
    displacement: str | None = None
    options: dict = field(default_factory=dict)

    def argv(self, out) -> list[str]:
        """The ``troughscan run`` command line (without ``troughscan``) that writes this collector's
        results folder ``out``: what a field task runs, and what a user types to re-run it alone."""
        argv = ["run", str(self.scans), "--reference", str(self.reference), "--out", str(out), "--overwrite", "--quiet"]
        if self.displacement is not None:
            argv += ["--displacement", self.displacement]
        for key, value in self.options.items():
            flag = "--" + key.replace("_", "-")
            if value is True:
                argv.append(flag)
            elif value is False:
                continue
            elif isinstance(value, (list, tuple)):
                argv.append(f"{flag}={','.join(_text(v) for v in value)}")
            else:
                argv.append(f"{flag}={_text(value)}")
        return argv

    def input_files(self) -> list[Path]:
        """The files this collector's run reads: the campaign, every scan file it lists, the
        reference and the displacement (when a file)."""
        files = [self.scans, *_campaign_files(self.scans), self.reference]
        if self.displacement is not None and Path(self.displacement).is_file():
            files.append(Path(self.displacement))
        return files


@dataclass(frozen=True)
class FieldSpec:
    """The field: its name, where it was read from, its collectors (in the file's order)."""

    name: str
    source: Path
    collectors: tuple[CollectorSpec, ...]

    def __len__(self) -> int:
        return len(self.collectors)

    def input_files(self) -> list[Path]:
        """Every file the field's runs read, and the field file itself."""
        out = [self.source] if self.source.is_file() else []
        for c in self.collectors:
            out += c.input_files()
        return out


def _text(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def load_field(path) -> FieldSpec:
    """Read ``FIELD`` (a TOML file, a folder with ``FIELD.toml``, or a folder of campaign folders).

    Everything is checked before any work: the TOML's syntax and keys, unique ids, positions, that
    every campaign, scan file and reference exists, and every option against ``troughscan run``'s
    parser. Raises :class:`~troughscan.errors.FileFormatError` (naming the file) or
    :class:`~troughscan.errors.InputError` (argument ``field``).
    """
    p = Path(path)
    if not p.exists():
        raise InputError("field", f"{path}: no such file or folder")
    if p.is_dir():
        if (p / FIELD_FILE).is_file():
            return _load_toml(p / FIELD_FILE)
        return _load_folder(p)
    return _load_toml(p)


def _load_toml(path: Path) -> FieldSpec:
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(path, f"cannot read the field file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(path, f"not valid TOML: {exc}") from None
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise FileFormatError(path, f"unknown key(s) {unknown}; expected {sorted(_TOP_KEYS)}")
    name = doc.get("name", path.parent.name)
    if not isinstance(name, str):
        raise FileFormatError(path, f"name: expected a string, got {name!r}")
    defaults = _options_table(path, doc.get("options", {}), "options")
    entries = doc.get("collector")
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise FileFormatError(path, "expected at least one [[collector]] table")
    base = path.parent
    collectors = []
    for k, e in enumerate(entries):
        where = f"collector[{k}]"
        unknown = sorted(set(e) - _COLLECTOR_KEYS)
        if unknown:
            raise FileFormatError(path, f"{where}: unknown key(s) {unknown}; expected {sorted(_COLLECTOR_KEYS)}")
        for key in ("id", "scans", "reference"):
            if not isinstance(e.get(key), str) or not e[key].strip():
                raise FileFormatError(path, f"{where}.{key}: expected a non-empty string, got {e.get(key)!r}")
        displacement = e.get("displacement")
        if displacement is not None and not isinstance(displacement, str):
            raise FileFormatError(path, f"{where}.displacement: expected a string, got {displacement!r}")
        if displacement is not None and (base / displacement).exists():
            displacement = str(base / displacement)
        options = {**defaults, **_options_table(path, e.get("options", {}), f"{where}.options")}
        collectors.append(
            CollectorSpec(
                id=e["id"],
                position_m=_position(path, e.get("position"), f"{where}.position"),
                scans=base / e["scans"],
                reference=base / e["reference"],
                displacement=displacement,
                options=options,
            )
        )
    return _checked(FieldSpec(name, path, tuple(collectors)))


def _load_folder(folder: Path) -> FieldSpec:
    collectors = []
    for sub in sorted(q for q in folder.iterdir() if q.is_dir() and not q.name.startswith(".")):
        campaign = sub / "campaign.json"
        if not campaign.is_file():
            continue
        try:
            doc = json.loads(campaign.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise FileFormatError(campaign, f"cannot read campaign JSON ({exc})") from None
        reference = doc.get("reference", "reference.ply") if isinstance(doc, dict) else "reference.ply"
        position = doc.get("field_position_m") if isinstance(doc, dict) else None
        collectors.append(
            CollectorSpec(sub.name, _position(campaign, position, "field_position_m"), campaign, sub / str(reference))
        )
    if not collectors:
        raise InputError("field", f"{folder} holds no {FIELD_FILE} and no subfolder with a campaign.json")
    return _checked(FieldSpec(folder.name, folder, tuple(collectors)))


def _position(path: Path, value, where: str) -> tuple[float, float] | None:
    if value is None:
        return None
    ok = isinstance(value, (list, tuple)) and len(value) == 2
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise FileFormatError(path, f"{where}: expected [x_east_m, y_north_m] (two finite numbers), got {value!r}")
    return float(value[0]), float(value[1])


def _options_table(path: Path, table, where: str) -> dict:
    """A table of ``run`` options by destination name; unknown and reserved keys refused."""
    if not isinstance(table, dict):
        raise FileFormatError(path, f"{where}: expected a table of `troughscan run` options, got {table!r}")
    known = _run_option_names()
    out = {}
    for key, value in table.items():
        dest = str(key).replace("-", "_")
        if dest in _RESERVED:
            raise FileFormatError(path, f"{where}: {key!r} is set by the field itself, not an option")
        if dest not in known:
            raise FileFormatError(path, f"{where}: unknown key {key!r}: not an option of `troughscan run`")
        if isinstance(value, dict):
            raise FileFormatError(path, f"{where}.{key}: expected a value, got a table")
        out[dest] = value
    return out


def _checked(spec: FieldSpec) -> FieldSpec:
    """Unique ids that are folder names, every input present, every collector's options parsed."""
    seen = set()
    for c in spec.collectors:
        if not _ID.match(c.id):
            raise FileFormatError(spec.source, f"collector id {c.id!r}: letters, digits and ._- only (a folder name)")
        if c.id in seen:
            raise FileFormatError(spec.source, f"duplicate collector id {c.id!r}")
        seen.add(c.id)
        for f in c.input_files():
            if not f.is_file():
                raise FileFormatError(f, f"collector {c.id}: no such file")
        try:
            run_arguments(c, Path("out"))
        except InputError as exc:
            raise FileFormatError(spec.source, f"collector {c.id}: {exc}") from None
    return spec


def _campaign_files(scans: Path) -> list[Path]:
    """The scan files a campaign JSON lists (none for an E57: it is its own scan file)."""
    if scans.suffix.lower() != ".json" or not scans.is_file():
        return []
    try:
        doc = json.loads(scans.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FileFormatError(scans, f"cannot read campaign JSON ({exc})") from None
    entries = doc.get("scans") if isinstance(doc, dict) else None
    if not isinstance(entries, list):
        raise FileFormatError(scans, 'expected {"scans": [{"file", "T_world_scan_approx"}, ...]}')
    files = []
    for e in entries:
        name = e.get("file") if isinstance(e, dict) else None
        if isinstance(name, str) and name.strip():
            f = scans.parent / name
            if f not in files:
                files.append(f)
    return files


def _run_parser() -> tuple[argparse.ArgumentParser, argparse.ArgumentParser]:
    """``troughscan``'s parser with only ``run`` in it, whose errors raise :class:`InputError`."""
    from ..cli import run

    top = argparse.ArgumentParser(prog="troughscan")
    sub = top.add_subparsers(dest="command", required=True)
    rp = run.add_parser(sub)

    def error(message):
        raise InputError("options", message)

    top.error = rp.error = error
    return top, rp


def _run_option_names() -> set[str]:
    _, rp = _run_parser()
    return {a.dest for a in rp._actions if a.option_strings and a.dest != "help"}


def run_arguments(collector: CollectorSpec, out) -> argparse.Namespace:
    """The parsed ``troughscan run`` arguments of ``collector`` writing ``out``: exactly what
    ``troughscan <collector.argv(out)>`` gives ``run`` (its ``_argv`` included, for the manifest).
    A bad option value is an :class:`InputError` with ``run``'s own message."""
    top, _ = _run_parser()
    argv = collector.argv(out)
    args = top.parse_args(argv)
    args._argv = argv
    return args
