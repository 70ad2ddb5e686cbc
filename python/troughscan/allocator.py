"""Transparent huge pages for glibc's ``malloc`` in troughscan's own processes (the command line, a field's
Dask workers).

glibc hands out every large block (the scans' arrays, the kernels' buffers, numpy's temporaries) as a
fresh ``mmap`` of 4 KiB pages: each page faults on first touch, the kernel zeroes it, and the block is
unmapped again when freed — thousands of times in a run. With the tunable ``glibc.malloc.hugetlb=1``
(glibc ≥ 2.35) ``malloc`` advises the kernel to back its blocks with 2 MiB transparent huge pages
(used where ``/sys/kernel/mm/transparent_hugepage/enabled`` is ``madvise`` or ``always``): 512× fewer
faults for the same memory and fewer TLB misses in the kernels' random access. Measured on the 2-core
machine (2026-12-17, machine index 0.99–1.17e7, runs off/on/on/off): ``troughscan demo`` 7.8–8.0 M →
0.56–0.76 M minor faults, system time 55–65 → 42–44 s, wall 234.5 / 266.0 → 233.8 / 231.8 s (−7 %),
CPU −5 %, peak resident set 2.98–3.11 → 2.99–3.15 GB; ``demo --quick`` 756–772k → 53k faults, wall
−15 %, user CPU −14 %; ``troughscan simulate`` (12 scans at 1/8, written) 2.06 M → 0.14 M faults,
system time 14.5 → 9–11 s, wall −6 %. The re-execution happens before any stage is imported (the top
level imports lazily): it costs the interpreter's start-up, about 0.1 s (it was about 1 s while the first
process imported every stage first).

A tunable is read when a process starts: the command line re-executes itself once with it
(:func:`reexec_with_huge_pages`), and a field's local cluster puts it in its nannies' pre-spawn
environment (:func:`huge_page_environment`). A ``glibc.malloc.hugetlb`` the user set is kept as it is, and
``TROUGHSCAN_HUGE_PAGES=0`` turns the whole thing off; elsewhere (not Linux, not glibc, or glibc < 2.35)
nothing changes. Library calls in a user's own interpreter are left to the user (start it with
``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``).
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Mapping, Sequence

__all__ = ["OPT_OUT", "TUNABLE", "huge_page_environment", "reexec_with_huge_pages"]

#: The glibc tunable (glibc ≥ 2.35): 1 = ``madvise(MADV_HUGEPAGE)`` on malloc's blocks.
TUNABLE = "glibc.malloc.hugetlb"
#: Set to ``0`` to leave the allocator as it is.
OPT_OUT = "TROUGHSCAN_HUGE_PAGES"
#: Set in the re-executed process: it does not re-execute again whatever its environment says.
_REEXECUTED = "_TROUGHSCAN_REEXECUTED"


def _glibc_has_tunable(libc: tuple[str, str] | None = None) -> bool:
    """Whether this process runs on glibc ≥ 2.35 (Linux), whose malloc reads :data:`TUNABLE`."""
    if libc is None:
        if not sys.platform.startswith("linux"):
            return False
        libc = platform.libc_ver()
    name, version = libc
    if name != "glibc":
        return False
    try:
        major, minor = (int(x) for x in version.split(".")[:2])
    except ValueError:
        return False
    return (major, minor) >= (2, 35)


def huge_page_environment(environ: Mapping[str, str], *, libc: tuple[str, str] | None = None) -> str | None:
    """The ``GLIBC_TUNABLES`` value a process started with ``environ`` should get for huge pages, or None
    when nothing is to change: not glibc ≥ 2.35 (``libc``: ``platform.libc_ver()``'s answer, by default
    this process's), :data:`OPT_OUT` = ``0``, or a ``glibc.malloc.hugetlb`` already set (the user's
    choice, kept). Other tunables in ``environ`` are kept and :data:`TUNABLE` appended to them."""
    if (environ.get(OPT_OUT) or "").strip() == "0" or not _glibc_has_tunable(libc):
        return None
    current = environ.get("GLIBC_TUNABLES") or ""
    if any(item.split("=", 1)[0].strip() == TUNABLE for item in current.split(":")):
        return None
    return f"{current}:{TUNABLE}=1" if current else f"{TUNABLE}=1"


def reexec_with_huge_pages(orig_argv: Sequence[str] | None = None) -> None:
    """Replace this process by the same command (``orig_argv``, default ``sys.orig_argv``: the interpreter,
    its options, the script or ``-m`` module and the arguments) with :data:`TUNABLE` set, when
    :func:`huge_page_environment` says so and this process was not re-executed already; else return.
    The process keeps its id, its standard streams and its signals' targets; its exit status is the new
    program's. Only the command line's entry point calls it (never a library call)."""
    argv = list(getattr(sys, "orig_argv", []) if orig_argv is None else orig_argv)
    if os.environ.get(_REEXECUTED) or not sys.executable or len(argv) < 2:
        return
    tunables = huge_page_environment(os.environ)
    if tunables is None:
        return
    env = {**os.environ, "GLIBC_TUNABLES": tunables, _REEXECUTED: "1"}
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execve(sys.executable, [sys.executable, *argv[1:]], env)
    except OSError:
        return  # the interpreter cannot be started again: run here, without huge pages
