"""Byte-level fuzz of every reader (hypothesis): corrupted copies of valid small files give a
result or a TroughscanError, never another exception. A fixed, derandomised example budget keeps
this file well under a minute; ``benchmarks/fuzz_readers.py --cases N`` runs the long version."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from fuzz_cases import KINDS, build_corpus, corrupt, run_case  # noqa: E402

#: Examples per reader: 22 readers × 25 ≈ 550 corrupted files per run (same ones every run).
EXAMPLES = 25


class Corpus(dict):
    """Reader name → (target, seed bytes), in ``folder``; a short repr for hypothesis' reports."""

    def __init__(self, folder: Path):
        super().__init__({t.name: (t, (folder / t.filename).read_bytes()) for t in build_corpus(folder)})
        self.folder = folder

    def __repr__(self) -> str:
        return f"Corpus({self.folder})"


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return Corpus(tmp_path_factory.mktemp("fuzz"))


NAMES = [
    "xyz", "csv", "txt", "pts", "ply", "ply_ascii", "las", "laz", "e57", "e57_multi", "mesh_ply", "stl", "stl_ascii",
    "obj", "off", "vtu", "inp", "displacement_csv", "displacement_applied", "campaign_json", "registration_json",
    "transform_json",
]  # fmt: skip


def test_every_reader_is_fuzzed(corpus):
    assert sorted(corpus) == sorted(NAMES)


def test_corruptions_change_the_bytes_as_documented():
    data = bytes(range(20)) + b" count 12 of 345\n"
    assert corrupt(data, "truncate", 5, 0, 0) == data[:5]
    assert corrupt(data, "bitflip", 3, 2, 0)[3] == 3 ^ 4
    assert corrupt(data, "insert", 2, 255, 2) == data[:2] + b"\xff" * 3 + data[2:]
    assert corrupt(data, "delete", 2, 0, 1) == data[:2] + data[4:]
    assert corrupt(data, "overwrite", 0, 7, 1) == b"\x07\x07" + data[2:]
    assert corrupt(data, "text_number", 0, 1, 5) == data.replace(b"345", b"999999999999")
    assert corrupt(data, "binary_number", 4, 4, 1) == data[:4] + (2**32 - 1).to_bytes(4, "little") + data[8:]


def test_ragged_init_transform_is_a_file_format_error(tmp_path):
    """Found by this fuzz: a deleted byte run in init.json made a ragged list, once a bare ValueError."""
    from troughscan.errors import FileFormatError
    from troughscan.io.inspection_files import read_transform_json

    (tmp_path / "init.json").write_text('{"T_reference_cloud": [[1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}')
    with pytest.raises(FileFormatError):
        read_transform_json(tmp_path / "init.json")


@pytest.mark.parametrize("name", NAMES)
@settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    kind=st.sampled_from(KINDS),
    pos=st.integers(0, 2**20),
    value=st.integers(0, 255),
    length=st.integers(0, 63),
)
def test_corrupted_file_gives_a_result_or_a_troughscan_error(corpus, name, kind, pos, value, length):
    target, seed = corpus[name]
    # run_case lets anything but a TroughscanError propagate: hypothesis reports the corruption
    assert run_case(target, seed, corpus.folder, kind, pos, value, length) in ("ok",) + ERRORS


ERRORS = ("FileFormatError", "InputError", "ResourceError", "UnitsError", "MeshError", "ConvergenceError")
