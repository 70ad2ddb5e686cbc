"""The run folder as a unit (troughscan.io.run_folder): manifest contract, refusals, locking, kills."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from troughscan.errors import FileFormatError, InputError
from troughscan.io.run_folder import (
    FORMAT,
    RunFolder,
    check_output_file,
    file_record,
    read_manifest,
    sha256_file,
    verify_outputs,
)

KEYS = [
    "format",
    "troughscan",
    "command",
    "argv",
    "options",
    "inputs",
    "outputs",
    "started",
    "finished",
    "machine",
    "versions",
    "results",
]


def _input(tmp_path, name="cloud.xyz", data=b"0 0 0\n1 2 3\n"):
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(data)
    return p


def _run(out, inputs=(), overwrite=False, files=("a.txt",), results=None):
    opts = {"z": (1.0, 2.0)}
    with RunFolder(out, command="focus", argv=["focus", "x"], options=opts, inputs=inputs, overwrite=overwrite) as run:
        for f in files:
            (run.path / f).parent.mkdir(parents=True, exist_ok=True)
            (run.path / f).write_text(f"content of {f}")
        run.results.update(results or {"uncertainty_mm": 3.16})
    return run


def test_manifest_follows_the_contract(tmp_path):
    inp = _input(tmp_path)
    out = tmp_path / "run"
    run = _run(out, inputs=[inp], files=("a.txt", "sub/b.txt"))
    doc = read_manifest(out)
    assert list(doc) == KEYS
    assert doc["format"] == FORMAT and doc["command"] == "focus" and doc["argv"] == ["focus", "x"]
    assert doc["options"] == {"z": [1.0, 2.0]}
    # The input's SHA-256 computed independently of the module.
    digest = hashlib.sha256(inp.read_bytes()).hexdigest()
    assert doc["inputs"] == [{"path": str(inp), "resolved": str(inp.resolve()), "bytes": 12, "sha256": digest}]
    assert [o["path"] for o in doc["outputs"]] == ["a.txt", "sub/b.txt"]
    for o in doc["outputs"]:
        data = (out / o["path"]).read_bytes()
        assert o["bytes"] == len(data) and o["sha256"] == hashlib.sha256(data).hexdigest()
    assert doc["started"] <= doc["finished"] and doc["finished"].endswith("+00:00")
    assert set(doc["machine"]) == {"hostname", "platform", "python", "cpus"}
    assert {"numpy", "scipy", "matplotlib"} <= set(doc["versions"]) and doc["versions"]["numpy"]
    assert doc["results"] == {"uncertainty_mm": 3.16}
    assert run.manifest == doc
    assert verify_outputs(out) == doc
    assert not list(tmp_path.glob(".run.*"))  # no partial, no lock left behind
    assert sha256_file(inp) == file_record(inp)["sha256"]


def test_results_are_strict_json(tmp_path):
    import numpy as np

    _run(tmp_path / "run", results={"sigma_mm": [np.float64(0.5), float("nan")], "n": np.int64(3), "inf": np.inf})
    assert read_manifest(tmp_path / "run")["results"] == {"sigma_mm": [0.5, None], "n": 3, "inf": None}


def test_read_manifest_refuses_absent_and_corrupt(tmp_path):
    with pytest.raises(FileFormatError, match="no manifest"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(FileFormatError, match="corrupt"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "other/1"}))
    with pytest.raises(FileFormatError, match="not a troughscan run manifest"):
        read_manifest(tmp_path)


def test_verify_outputs_sees_a_changed_or_added_file(tmp_path):
    _run(tmp_path / "run")
    (tmp_path / "run" / "a.txt").write_text("changed")
    with pytest.raises(FileFormatError, match="differs"):
        verify_outputs(tmp_path / "run")
    _run(tmp_path / "run2")
    (tmp_path / "run2" / "extra.txt").write_text("x")
    with pytest.raises(FileFormatError, match="not in the manifest"):
        verify_outputs(tmp_path / "run2")


def test_a_second_run_into_a_finished_folder_is_refused_not_merged(tmp_path):
    out = tmp_path / "run"
    _run(out, files=("a.txt",))
    with pytest.raises(InputError, match="earlier `troughscan focus` run.*--overwrite"):
        _run(out, files=("b.txt",))
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "manifest.json"]
    _run(out, files=("b.txt",), overwrite=True)  # replaces, never merges
    assert sorted(p.name for p in out.iterdir()) == ["b.txt", "manifest.json"]
    verify_outputs(out)


def test_overwrite_never_clears_foreign_files(tmp_path):
    foreign = tmp_path / "mine"
    _input(foreign, "thesis.tex")
    with pytest.raises(InputError, match="not a troughscan run"):
        _run(foreign, overwrite=True)
    assert (foreign / "thesis.tex").exists()
    out = tmp_path / "run"
    _run(out)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="no run wrote"):
        _run(out, overwrite=True)
    assert (out / "notes.txt").read_text() == "mine"


def test_an_empty_folder_is_filled(tmp_path):
    (tmp_path / "run").mkdir()
    _run(tmp_path / "run")
    verify_outputs(tmp_path / "run")


def test_an_existing_file_as_out_is_refused(tmp_path):
    f = _input(tmp_path, "out")
    with pytest.raises(InputError, match="existing file"):
        _run(f)


def test_an_input_in_the_output_folder_is_refused_before_work_a_subfolder_is_fine(tmp_path):
    inp = _input(tmp_path / "reg", "merged.ply")
    with pytest.raises(InputError, match="would replace"):
        RunFolder(tmp_path / "reg", command="inspect", inputs=[inp])  # refused at construction
    with pytest.raises(InputError, match="would replace"):
        RunFolder(tmp_path, command="inspect", inputs=[inp])  # any depth
    with pytest.raises(InputError, match="is an input"):
        RunFolder(inp.parent, command="report", inputs=[inp.parent])
    run = RunFolder(tmp_path / "reg" / "insp", command="inspect", inputs=[inp])
    with pytest.raises(InputError, match="would replace"):
        run.add_input(_input(tmp_path / "reg" / "insp", "init.json"))
    with pytest.raises(FileFormatError, match="no such file"):
        run.add_input(tmp_path / "absent.json")
    (tmp_path / "reg" / "insp" / "init.json").unlink()
    _run(tmp_path / "reg" / "insp", inputs=[inp])
    assert inp.read_bytes() == b"0 0 0\n1 2 3\n"


def test_a_failed_run_leaves_nothing_and_the_old_folder_whole(tmp_path):
    out = tmp_path / "run"
    _run(out)
    before = read_manifest(out)
    with pytest.raises(RuntimeError):
        with RunFolder(out, command="focus", overwrite=True) as run:
            (run.path / "new.txt").write_text("half")
            raise RuntimeError("boom")
    assert read_manifest(out) == before and verify_outputs(out)
    assert not list(tmp_path.glob(".run.*"))


def test_a_concurrent_run_is_refused(tmp_path):
    out = tmp_path / "run"
    with RunFolder(out, command="focus") as first:
        with pytest.raises(InputError, match=f"another troughscan run \\(pid {os.getpid()}\\) is writing"):
            RunFolder(out, command="focus").__enter__()
        (first.path / "a.txt").write_text("a")
    verify_outputs(out)


def test_a_concurrent_run_in_another_process_is_refused(tmp_path):
    out = tmp_path / "run"
    code = textwrap.dedent(
        f"""
        import sys, time
        from troughscan.io.run_folder import RunFolder
        with RunFolder({str(out)!r}, command="focus") as run:
            print("in", flush=True)
            sys.stdin.readline()
        """
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "in"
        with pytest.raises(InputError, match=f"pid {holder.pid}"):
            _run(out)
    finally:
        holder.communicate("\n", timeout=60)
    assert holder.returncode == 0
    assert read_manifest(out)["outputs"] == []


def test_a_killed_run_leaves_only_a_partial_sibling_and_the_next_run_cleans_it(tmp_path):
    out = tmp_path / "run"
    _run(out, files=("scan_01.ply", "scan_02.ply"))
    before = read_manifest(out)
    # SIGKILL at the worst point: every new file written, the manifest not yet.
    code = textwrap.dedent(
        f"""
        import os, signal
        import troughscan.io.run_folder as rf
        rf._write_manifest = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
        with rf.RunFolder({str(out)!r}, command="simulate", overwrite=True) as run:
            (run.path / "scan_01.ply").write_text("new")
        """
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == -signal.SIGKILL, r.stderr
    partial = list(tmp_path.glob(".run.partial-*"))
    assert len(partial) == 1 and [p.name for p in partial[0].iterdir()] == ["scan_01.ply"]
    assert read_manifest(out) == before and verify_outputs(out)  # the old run, whole
    _run(out, files=("scan_03.ply",), overwrite=True)  # the lock died with the process
    assert not list(tmp_path.glob(".run.*"))
    assert [o["path"] for o in verify_outputs(out)["outputs"]] == ["scan_03.ply"]


def test_stage_folders_in_one_unit(tmp_path):
    inp = _input(tmp_path, "site.e57")
    out = tmp_path / "run"
    with RunFolder(out, command="run", inputs=[inp]) as unit:
        with unit.stage("registration", command="register", inputs=[inp]) as reg:
            (reg.path / "merged.ply").write_text("cloud")
            reg.results["uncertainty_mm"] = 3.1
        with unit.stage("inspection", command="inspect", inputs=[reg.path / "merged.ply"]) as ins:
            (ins.path / "inspection.json").write_text("{}")
        unit.results["stages"] = ["registration", "inspection"]
    top = verify_outputs(out)
    assert [o["path"] for o in top["outputs"]] == [
        "inspection/inspection.json",
        "inspection/manifest.json",
        "registration/manifest.json",
        "registration/merged.ply",
    ]
    assert verify_outputs(out / "registration")["results"] == {"uncertainty_mm": 3.1}
    ins_doc = verify_outputs(out / "inspection")
    assert ins_doc["inputs"][0]["path"] == str(out / "registration" / "merged.ply")  # not the .partial path
    assert ins_doc["inputs"][0]["sha256"] == sha256_file(out / "registration" / "merged.ply")


def test_single_file_output_checks(tmp_path):
    reg = tmp_path / "reg"
    _run(reg, files=("registration.json",))
    with pytest.raises(InputError, match="file of the input folder"):
        check_output_file(reg / "registration.json", [reg])
    with pytest.raises(InputError, match="inside the run folder"):
        check_output_file(reg / "report.html", [])
    with pytest.raises(InputError, match="existing folder"):
        check_output_file(reg, [])
    with pytest.raises(InputError, match="is an input"):
        check_output_file(reg / "a.txt", [reg / "a.txt"])
    assert check_output_file(tmp_path / "report.html", [reg]) == tmp_path / "report.html"


def test_a_digest_recorded_by_the_writer_is_taken_only_while_the_file_is_unchanged(tmp_path):
    with RunFolder(tmp_path / "run", command="simulate", argv=[]) as run:
        for name in ("kept.bin", "changed.bin"):
            (run.path / name).write_bytes(b"scan bytes")
            # a stand-in digest: the manifest shows whether it was taken or the file hashed again
            run.record_output(run.path / name, "f" * 64)
        (run.path / "changed.bin").write_bytes(b"other, longer bytes")
        (run.path / "unrecorded.bin").write_bytes(b"x")
    digests = {o["path"]: o["sha256"] for o in read_manifest(tmp_path / "run")["outputs"]}
    assert digests["kept.bin"] == "f" * 64
    assert digests["changed.bin"] == hashlib.sha256(b"other, longer bytes").hexdigest()
    assert digests["unrecorded.bin"] == hashlib.sha256(b"x").hexdigest()
    with pytest.raises(ValueError):
        run.record_output(tmp_path / "elsewhere.bin", "0" * 64)
