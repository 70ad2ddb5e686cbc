"""glibc's malloc on transparent huge pages in troughscan's own processes: the tunable's rules, and the
command line re-executing itself with it (its blocks then backed by huge pages where the kernel has them)."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from troughscan.allocator import OPT_OUT, TUNABLE, huge_page_environment

GLIBC = ("glibc", "2.36")


def test_the_tunable_is_added_kept_or_left_alone():
    assert huge_page_environment({}, libc=GLIBC) == f"{TUNABLE}=1"
    # The user's other tunables are kept, theirs for huge pages wins (either value), and the opt-out holds.
    assert huge_page_environment({"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}, libc=GLIBC) == (
        f"glibc.malloc.arena_max=2:{TUNABLE}=1"
    )
    assert huge_page_environment({"GLIBC_TUNABLES": f"{TUNABLE}=0"}, libc=GLIBC) is None
    assert huge_page_environment({"GLIBC_TUNABLES": f"glibc.malloc.arena_max=2:{TUNABLE}=2"}, libc=GLIBC) is None
    assert huge_page_environment({OPT_OUT: "0"}, libc=GLIBC) is None
    assert huge_page_environment({OPT_OUT: "1"}, libc=GLIBC) == f"{TUNABLE}=1"
    # glibc before 2.35 has no such tunable; musl and others have no glibc tunables at all.
    for libc in (("glibc", "2.31"), ("glibc", "2.35.1"), ("", ""), ("musl", "1.2"), ("glibc", "x")):
        expected = f"{TUNABLE}=1" if libc == ("glibc", "2.35.1") else None
        assert huge_page_environment({}, libc=libc) == expected, libc


#: Run twice when the command re-executes: prints GLIBC_TUNABLES and how many kB of a fresh 64 MiB
#: malloc block the kernel backed with huge pages, then runs a command that parses and fails at once.
_SCRIPT = textwrap.dedent(
    """
    import ctypes, os, sys

    def anon_huge_kb():
        for line in open("/proc/self/smaps_rollup"):
            if line.startswith("AnonHugePages:"):
                return int(line.split()[1])
        return 0

    libc = ctypes.CDLL(None)
    libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
    before, n = anon_huge_kb(), 64 << 20
    ctypes.memset(libc.malloc(n), 1, n)
    print(os.environ.get("GLIBC_TUNABLES"), anon_huge_kb() - before, os.getpid(), flush=True)
    sys.argv = ["troughscan", "report", "--out", sys.argv[1] + "/r.html", "--registration", sys.argv[1]]
    from troughscan.cli import main
    sys.exit(main())
    """
)


def _thp_available() -> bool:
    try:
        mode = Path("/sys/kernel/mm/transparent_hugepage/enabled").read_text()
    except OSError:
        return False
    return "[never]" not in mode


@pytest.mark.skipif(huge_page_environment({}) is None, reason="not glibc ≥ 2.35 on Linux")
def test_the_command_line_reexecutes_itself_onto_huge_pages(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("GLIBC_TUNABLES", OPT_OUT)}
    missing = str(tmp_path / "missing")
    done = subprocess.run([sys.executable, "-c", _SCRIPT, missing], env=env, capture_output=True, text=True)
    lines = [line.split() for line in done.stdout.splitlines()]
    # Once without the tunable, then (the same process: the same id) once with it; the command's own
    # error and status come from the second.
    assert [line[0] for line in lines] == ["None", f"{TUNABLE}=1"], done.stdout
    assert lines[0][2] == lines[1][2]
    assert done.returncode == 2 and done.stderr.count("troughscan report: error:") == 1
    if _thp_available():
        assert int(lines[1][1]) >= 32 * 1024  # at least half the block on 2 MiB pages
    # Opted out: one run, no tunable.
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT, missing], env={**env, OPT_OUT: "0"}, capture_output=True, text=True
    )
    assert [line.split()[0] for line in done.stdout.splitlines()] == ["None"] and done.returncode == 2
    # A call from Python (main with its arguments) never re-executes.
    from troughscan.cli import main

    assert main(["report", "--out", missing + "/r.html", "--registration", missing]) == 2
