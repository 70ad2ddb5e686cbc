"""Reading a field (FIELD.toml, a folder) and refusing bad input before any work: one troughscan error,
one line from the command, exit status 2 (issue 17). No cluster is started here."""

import json

import pytest

from troughscan.cli import main
from troughscan.errors import FileFormatError, InputError
from troughscan.field import check_field_output, load_field
from troughscan.field.cluster import field_client, memory_limit_bytes, rust_threads
from troughscan.field.spec import run_arguments
from troughscan.field.task import is_done

IDENTITY = [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]


def _campaign(folder, scans=("scan_01.ply", "scan_02.ply"), make=True):
    folder.mkdir(parents=True, exist_ok=True)
    doc = {"scans": [{"file": f, "T_world_scan_approx": IDENTITY} for f in scans], "reference": "reference.ply"}
    (folder / "campaign.json").write_text(json.dumps(doc))
    for f in scans if make else ():
        (folder / f).write_bytes(b"ply\n")
    (folder / "reference.ply").write_bytes(b"ply\n")
    return folder / "campaign.json"


def _field(tmp_path, body: str):
    _campaign(tmp_path / "A")
    _campaign(tmp_path / "B")
    path = tmp_path / "FIELD.toml"
    path.write_text(body)
    return path


GOOD = """
name = "loop 1"
[options]
rays = 2e4
[[collector]]
id = "A"
position = [0.0, 0.0]
scans = "A/campaign.json"
reference = "A/reference.ply"
options = { gate = "15cm", z = [-1.0, 1.0] }
[[collector]]
id = "B"
position = [13.0, 0.0]
scans = "B/campaign.json"
reference = "B/reference.ply"
"""


def _one_error_line(capsys, command="field"):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"troughscan {command}: error: "), err
    return err[0]


def test_a_field_file_gives_each_collector_its_run_command_line(tmp_path):
    spec = load_field(_field(tmp_path, GOOD))
    assert spec.name == "loop 1" and [c.id for c in spec.collectors] == ["A", "B"]
    a = spec.collectors[0]
    assert a.position_m == (0.0, 0.0) and a.options == {"rays": 2e4, "gate": "15cm", "z": [-1.0, 1.0]}
    args = run_arguments(a, tmp_path / "out" / "A")
    # `run`'s own parser read the options: units, lists, the field's defaults under the collector's own.
    assert args.rays == 20000 and args.gate == pytest.approx(0.15) and args.z == (-1.0, 1.0)
    assert args.command == "run" and args.quiet and args.overwrite
    assert args._argv[:2] == ["run", str(a.scans)]
    assert run_arguments(spec.collectors[1], tmp_path / "B").gate == pytest.approx(0.20)  # run's default
    assert {p.name for p in a.input_files()} == {"campaign.json", "scan_01.ply", "scan_02.ply", "reference.ply"}
    # Nothing ran there yet: not done.
    assert not is_done(tmp_path / "out" / "A", args)


def test_a_folder_of_campaigns_is_a_field(tmp_path):
    _campaign(tmp_path / "north")
    _campaign(tmp_path / "south")
    (tmp_path / "notes").mkdir()
    spec = load_field(tmp_path)
    assert [c.id for c in spec.collectors] == ["north", "south"]
    assert spec.collectors[0].reference == tmp_path / "north" / "reference.ply"
    assert spec.collectors[0].position_m is None


@pytest.mark.parametrize(
    "body, message",
    [
        ("[[collector]\nid = 'A'", "not valid TOML"),
        ("colour = 'red'\n" + GOOD, "unknown key(s) ['colour']"),
        (GOOD.replace('id = "B"', 'id = "B"\nrow = 3'), "unknown key(s) ['row']"),
        (GOOD.replace("rays = 2e4", "ray = 2e4"), "unknown key 'ray'"),
        (GOOD.replace("rays = 2e4", "out = 'x'"), "set by the field itself"),
        (GOOD.replace('id = "B"', 'id = "A"'), "duplicate collector id 'A'"),
        (GOOD.replace('id = "B"', 'id = "../B"'), "a folder name"),
        (GOOD.replace("[13.0, 0.0]", "[13.0]"), "two finite numbers"),
        (GOOD.replace('gate = "15cm"', 'gate = "50"'), "collector A: "),
        (GOOD.replace("rays = 2e4", "rays = 'many'"), "--rays"),
        ('name = "empty"\n', "at least one [[collector]]"),
    ],
)
def test_bad_field_files_are_one_error_before_any_work(tmp_path, capsys, body, message):
    path = _field(tmp_path, body)
    with pytest.raises(FileFormatError, match=None) as exc:
        load_field(path)
    assert message in str(exc.value)
    assert main(["field", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert message in _one_error_line(capsys)
    assert not (tmp_path / "out").exists()


def test_a_missing_field_or_scan_file_is_one_error(tmp_path, capsys):
    assert main(["field", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out")]) == 2
    assert "no such file or folder" in _one_error_line(capsys)
    path = _field(tmp_path, GOOD)
    (tmp_path / "B" / "scan_02.ply").unlink()
    assert main(["field", str(path), "--out", str(tmp_path / "out")]) == 2
    line = _one_error_line(capsys)
    assert "collector B: no such file" in line and "scan_02.ply" in line


def test_an_output_that_is_or_holds_an_input_is_refused(tmp_path, capsys):
    path = _field(tmp_path, GOOD)
    spec = load_field(path)
    for out in (tmp_path, tmp_path / "A", tmp_path / "A" / "campaign.json"):
        with pytest.raises(InputError):
            check_field_output(spec, out)
    assert main(["field", str(path), "--out", str(tmp_path / "A")]) == 2
    assert "holds the input" in _one_error_line(capsys)
    other = tmp_path / "other"
    other.mkdir()
    (other / "mine.txt").write_text("not a field run")
    assert main(["field", str(path), "--out", str(other)]) == 2
    assert "not a troughscan field run" in _one_error_line(capsys)
    check_field_output(spec, tmp_path / "fresh")  # a new folder is fine


def test_cluster_options_are_checked(tmp_path, capsys):
    assert memory_limit_bytes("6GB") == 6_000_000_000 and memory_limit_bytes("512MiB") == 512 * 2**20
    assert memory_limit_bytes("none") is None
    with pytest.raises(InputError):
        memory_limit_bytes("lots")
    with pytest.raises(InputError):
        memory_limit_bytes("10MB")
    # Workers × native threads never exceed the cores.
    assert rust_threads(2, cores=2) == 1 and rust_threads(1, cores=8) == 8 and rust_threads(3, cores=8) == 2
    assert rust_threads(4, cores=2) == 1
    path = _field(tmp_path, GOOD)
    assert main(["field", str(path), "--out", str(tmp_path / "out"), "--memory-limit", "lots"]) == 2
    assert "--memory-limit" in _one_error_line(capsys)
    with pytest.raises(SystemExit) as stop:  # argparse's own refusal
        main(["field", str(path), "--out", str(tmp_path / "out"), "--threads", "0"])
    assert stop.value.code == 2 and "argument --threads: must be ≥ 1" in capsys.readouterr().err
    # A scheduler's cluster has its own workers and threads: refused before connecting to it.
    argv = ["field", str(path), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9", "--threads", "2"]
    assert main(argv) == 2
    assert "scheduler address" in _one_error_line(capsys)
    with pytest.raises(InputError):
        with field_client(threads=0):
            pass


def test_simulate_field_refuses_a_length_without_whole_bays(tmp_path, capsys):
    assert main(["simulate-field", "--collectors", "2", "--length", "5", "--out", str(tmp_path / "f")]) == 2
    assert "even length" in _one_error_line(capsys, "simulate-field")
    assert not (tmp_path / "f").exists()
