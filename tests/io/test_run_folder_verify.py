"""A run folder's outputs and inputs checked against its manifest, with and without a trusted stat
record: an unchanged size and modification time stand for the content; any other change is hashed
and caught."""

import os

import pytest

from troughscan.errors import FileFormatError
from troughscan.io import run_folder
from troughscan.io.run_folder import RunFolder, file_reading, read_manifest, verify_inputs, verify_outputs


@pytest.fixture()
def run(tmp_path):
    source = tmp_path / "scan.txt"
    source.write_text("points\n" * 100)
    out = tmp_path / "out"
    with RunFolder(out, command="focus", argv=["focus"], options={}, inputs=[source]) as r:
        (r.path / "a.json").write_text('{"x": 1}\n')
        (r.path / "sub").mkdir()
        (r.path / "sub" / "b.txt").write_text("b" * 64)
    return out, source


def _trusted(readings):
    return {k: v["reading"][:3] for k, v in readings.items()}


def test_a_trusted_reading_is_not_hashed_and_any_change_is(run, monkeypatch):
    out, source = run
    hashed = []
    real = run_folder.sha256_file
    monkeypatch.setattr(run_folder, "sha256_file", lambda p: hashed.append(os.path.basename(p)) or real(p))
    outputs, inputs = {}, {}
    doc = verify_outputs(out, readings=outputs)
    verify_inputs(doc, readings=inputs)
    assert sorted(hashed) == ["a.json", "b.txt", "scan.txt"] and all(r["hashed"] for r in outputs.values())
    assert outputs["sub/b.txt"]["reading"][:2] == file_reading(out / "sub" / "b.txt")
    hashed.clear()
    verify_outputs(out, trusted=_trusted(outputs))
    verify_inputs(doc, trusted=_trusted(inputs))
    assert hashed == []
    # The same size, new content and modification time: hashed and refused, naming the file.
    b = out / "sub" / "b.txt"
    b.write_text("c" * 64)
    with pytest.raises(FileFormatError, match="b.txt"):
        verify_outputs(out, trusted=_trusted(outputs))
    # The same content, only touched: hashed, accepted.
    b.write_text("b" * 64)
    os.utime(b, ns=(b.stat().st_atime_ns, b.stat().st_mtime_ns - 10**10))
    hashed.clear()
    verify_outputs(out, trusted=_trusted(outputs))
    assert hashed == ["b.txt"]
    # An input changed at the same size: refused, naming it.
    source.write_text("POINTS\n" * 100)
    with pytest.raises(FileFormatError, match="scan.txt"):
        verify_inputs(read_manifest(out), trusted=_trusted(inputs))


def test_a_missing_or_added_file_is_refused_before_anything_is_hashed(run, monkeypatch):
    out, source = run
    (out / "extra.txt").write_text("x")
    monkeypatch.setattr(run_folder, "sha256_file", lambda p: pytest.fail(f"hashed {p}"))
    with pytest.raises(FileFormatError, match="extra.txt.*not in the manifest"):
        verify_outputs(out)
    (out / "extra.txt").unlink()
    (out / "a.json").unlink()
    with pytest.raises(FileFormatError, match="a.json.*missing"):
        verify_outputs(out)
    source.unlink()
    with pytest.raises(FileFormatError, match="scan.txt"):
        verify_inputs(read_manifest(out))
