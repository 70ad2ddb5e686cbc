"""Provenance of a report: what each stage folder's ``manifest.json`` records (the shared run-folder
contract, :mod:`troughscan.io.run_folder`) — the command and its arguments, every option, the input
files with size and SHA-256, the versions, start and end times, the machine — and whether the
folder's outputs are still the files the stage wrote (their SHA-256 recomputed now).

A folder written before manifests existed (or by another tool) has no ``manifest.json``: the
report says "no manifest" for it instead of guessing. A manifest that exists but cannot be read is
a :class:`~troughscan.errors.FileFormatError`, never silently skipped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..io.run_folder import MANIFEST

__all__ = ["MANIFEST", "StageProvenance", "add_provenance_section", "stage_provenance"]


@dataclass(frozen=True)
class StageProvenance:
    """The provenance of one stage folder: its ``manifest`` (None: the folder has none) and, per
    output the manifest lists, whether the file in the folder still has the recorded SHA-256."""

    stage: str
    folder: Path
    manifest: dict | None
    outputs_unchanged: tuple = ()

    @property
    def has_manifest(self) -> bool:
        return self.manifest is not None


def stage_provenance(stage: str, folder) -> StageProvenance:
    """Read ``folder/manifest.json`` of the stage named ``stage`` (``"registration"``, …) and check
    every listed output against its recorded SHA-256 (``None`` for an output no longer there)."""
    from ..io.run_folder import read_manifest, sha256_file

    folder = Path(folder)
    if not (folder / MANIFEST).is_file():
        return StageProvenance(stage, folder, None)
    manifest = read_manifest(folder)
    unchanged = []
    for o in manifest.get("outputs", []):
        p = folder / str(o.get("path", ""))
        unchanged.append(sha256_file(p) == o.get("sha256") if p.is_file() else None)
    return StageProvenance(stage, folder, manifest, tuple(unchanged))


def _option_text(v) -> str | float | int | bool | None:
    if v is None or isinstance(v, (str, int, float, bool)):
        return v
    return json.dumps(v, ensure_ascii=False)


def add_provenance_section(rep, provenances, prefix: str = "") -> None:
    """The provenance of each stage folder: run, inputs (size, SHA-256), options, outputs (still as
    written?), versions; "no manifest" for a folder without one."""
    rep.heading("Provenance: inputs, options, versions, times, machine", id=f"{prefix}provenance")
    for p in provenances:
        stage = p.stage
        rep.heading(f"{stage.capitalize()} — {p.folder}", level=3, id=f"{prefix}provenance-{stage}")
        m = p.manifest
        if m is None:
            rep.paragraph(
                f"no manifest: {p.folder} has no {MANIFEST} (written before manifests existed, or by another "
                "tool); its inputs, options and versions are not recorded.",
                cls="bad",
            )
            continue
        machine = m.get("machine", {})
        rep.table(
            f"{prefix}provenance-{stage}-run",
            f"The {m.get('command', stage)} run that wrote this folder",
            ["item", "value"],
            [
                ["command", m.get("command")],
                ["arguments", " ".join(str(a) for a in m.get("argv", []))],
                ["troughscan", m.get("troughscan")],
                ["manifest format", m.get("format")],
                ["started (UTC)", m.get("started")],
                ["finished (UTC)", m.get("finished")],
                ["hostname", machine.get("hostname")],
                ["platform", machine.get("platform")],
                ["python", machine.get("python")],
                ["cpus", machine.get("cpus")],
            ],
        )
        rep.table(
            f"{prefix}provenance-{stage}-inputs",
            "Input files (SHA-256 of their content when the stage read them)",
            ["path", "resolved", "bytes", "SHA-256"],
            [[i.get("path"), i.get("resolved"), i.get("bytes"), i.get("sha256")] for i in m.get("inputs", [])],
        )
        rep.table(
            f"{prefix}provenance-{stage}-options",
            "Every option of the run, as parsed",
            ["option", "value"],
            [[k, _option_text(v)] for k, v in m.get("options", {}).items()],
        )
        status = {True: "yes", False: "CHANGED since the run", None: "missing"}
        rep.table(
            f"{prefix}provenance-{stage}-outputs",
            "Output files (relative to the folder); 'as written': the file's SHA-256 now equals the recorded one",
            ["path", "bytes", "SHA-256", "as written"],
            [
                [o.get("path"), o.get("bytes"), o.get("sha256"), status[u]]
                for o, u in zip(m.get("outputs", []), p.outputs_unchanged, strict=False)
            ],
        )
        rep.table(
            f"{prefix}provenance-{stage}-versions",
            "Versions of troughscan's dependencies",
            ["package", "version"],
            [[k, v] for k, v in m.get("versions", {}).items()],
        )
