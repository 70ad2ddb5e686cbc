"""The top level imports each name on first use (``__init__.pyi``): ``import troughscan`` and the command
line's start import no stage, so the command re-executes itself onto huge pages before any real work."""

import ast
import subprocess
import sys
from pathlib import Path

import troughscan as ts


def _run(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return done.stdout.strip()


def test_importing_the_package_and_the_command_line_imports_no_stage():
    loaded = _run(
        "import sys, troughscan, troughscan.cli; "
        "print(sorted(m for m in sys.modules if m == 'numpy' or m.startswith(('troughscan.scanner', "
        "'troughscan.registration', 'troughscan._core'))))"
    )
    assert loaded == "[]"


def test_every_public_name_resolves_and_is_in_the_stub():
    stub = ast.parse(Path(ts.__file__).with_suffix(".pyi").read_text())
    names = {a.name for node in stub.body if isinstance(node, ast.ImportFrom) and node.module for a in node.names}
    assert set(ts.__all__) - {"__version__"} == names
    for name in ts.__all__:
        assert getattr(ts, name) is not None, name
    assert {"Collector", "geometry", "report"} <= set(dir(ts))
    assert isinstance(ts.__version__, str)


def test_the_compare_function_shadows_its_subpackage_whatever_is_imported_first():
    # (importing the subpackage sets the package's attribute to it, unless guarded)
    out = _run("import troughscan.compare.m3c2, troughscan as ts; print(callable(ts.compare), ts.compare.__module__)")
    assert out == "True troughscan.compare.campaigns"
