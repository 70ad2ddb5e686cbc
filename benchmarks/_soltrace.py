"""NREL SolTrace's ray-tracing core for the benchmarks: built from its public source (BSD-3;
github.com/NREL/SolTrace, not a troughscan dependency) and run on a ``.stinput`` file.

``build()`` compiles, into ``benchmarks/.soltrace/`` (from the local mirror of the repository when
there is one, else a shallow ``git clone``):

- ``coretrace_api.so`` — the core, as the issue builds it:
  ``g++ -O3 -DNDEBUG -std=c++11 -D__64BIT__ -fPIC -shared -Icoretrace coretrace/*.cpp -lpthread``;
- ``strace`` — SolTrace's own command-line driver (``coretrace/strace/main.cpp``):
  ``strace FILE.stinput NRAYS MAXRAYS SEED SUNSHAPE ERRORS POINTFOCUS`` writes ``FILE.stinput.rays``;
- ``strace_reader.so`` — the same ``main.cpp`` built as a library (``-Dmain=strace_main``), so that
  :func:`trace` loads a file with **SolTrace's own reader** (``read_system``) in-process and reads
  the intersections back as arrays instead of a text dump of every ray (GBs at 1e7 rays).

``trace_trough(aperture=, focal_length=, length=, receiver_diameter=, sun=, sun_parameter=,
slope_error=, rays=)`` exports the design trough with troughscan's SolTrace writer and traces it
(a dict: the run's fields and ``rays``), for the speed comparison.

``trace(stinput, rays=..., seed=...)`` traces the file's system (single-threaded, as SolTrace's core
runs one context per thread) and returns the intercept factor γ = rays absorbed by the receiver
stage / rays reflected by the mirror stage, its binomial standard error, the counts, and the rate
(mirror rays per second of ``st_sim_run``). Surface files named in the ``.stinput`` are resolved
from its folder, as the GUI does.

    python benchmarks/_soltrace.py FILE.stinput [--rays N] [--seed S] [--via library|strace]
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import fcntl
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
BUILD_DIR = HERE / ".soltrace"
MIRROR = Path("/work/.mirror/NREL+SolTrace/repo")
UPSTREAM = "https://github.com/NREL/SolTrace"
CXXFLAGS = ["-O3", "-DNDEBUG", "-std=c++11", "-D__64BIT__", "-fPIC", "-w"]
#: A batch of at most this many mirror rays per st_sim_run: coretrace keeps every intersection
#: (positions, cosines, maps: ~0.2 kB per ray here), so 1e7 rays in one run would need GBs.
BATCH = 1_000_000


@dataclass(frozen=True)
class SolTraceRun:
    """One trace of a ``.stinput`` by SolTrace's core.

    Attributes
    ----------
    intercept_factor : float
        Rays absorbed by the receiver (stage 2) / rays reflected by the mirror (stage 1).
    sigma : float
        Its Monte-Carlo (binomial) standard error.
    mirror_rays : int
        Rays reflected by the mirror.
    receiver_rays : int
        Of those, rays that reached the receiver.
    sun_rays : int
        Sun rays SolTrace generated to get them (its sun box is larger than the aperture).
    seconds : float
        Time in ``st_sim_run`` (s).
    rays_per_second : float
        Mirror rays (hits, the rays a tracer starts over the aperture) per second.
    commit : str
        SolTrace commit built.
    """

    intercept_factor: float
    sigma: float
    mirror_rays: int
    receiver_rays: int
    sun_rays: int
    seconds: float
    rays_per_second: float
    commit: str


def _run(cmd, **kw):
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **kw)


def _fetch_source(dest: Path) -> str:
    """Extract coretrace (and its licence) into ``dest``; return the commit."""
    dest.mkdir(parents=True, exist_ok=True)
    if MIRROR.exists():
        git = ["git", f"--git-dir={MIRROR}"]
        commit = subprocess.run([*git, "rev-parse", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()
        archive = subprocess.run([*git, "archive", "HEAD", "coretrace", "LICENSE.md"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
        return commit
    with tempfile.TemporaryDirectory() as tmp:
        _run(["git", "clone", "--depth", "1", UPSTREAM, tmp + "/SolTrace"])
        commit = subprocess.run(
            ["git", "-C", tmp + "/SolTrace", "rev-parse", "HEAD"], check=True, capture_output=True, text=True
        ).stdout.strip()
        shutil.copytree(tmp + "/SolTrace/coretrace", dest / "coretrace")
        shutil.copy(tmp + "/SolTrace/LICENSE.md", dest / "LICENSE.md")
    return commit


def build(force: bool = False) -> Path:
    """Build coretrace, ``strace`` and the reader library into ``benchmarks/.soltrace`` (once;
    ``force`` rebuilds); return that folder. Safe to call from concurrent processes (file lock)."""
    BUILD_DIR.mkdir(exist_ok=True)
    (BUILD_DIR / ".gitignore").write_text("*\n")
    products = [BUILD_DIR / n for n in ("coretrace_api.so", "strace_reader.so", "strace", "COMMIT")]
    with open(BUILD_DIR / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not force and all(p.exists() for p in products):
            return BUILD_DIR
        src = BUILD_DIR / "src"
        shutil.rmtree(src, ignore_errors=True)
        commit = _fetch_source(src)
        core = sorted(str(p) for p in (src / "coretrace").glob("*.cpp"))
        inc = f"-I{src / 'coretrace'}"
        link = [f"-L{BUILD_DIR}", "-l:coretrace_api.so", "-Wl,-rpath,$ORIGIN", "-lpthread"]
        main = str(src / "coretrace" / "strace" / "main.cpp")
        _run(["g++", *CXXFLAGS, "-shared", inc, *core, "-o", str(BUILD_DIR / "coretrace_api.so"), "-lpthread"])
        _run(
            [
                "g++",
                *CXXFLAGS,
                "-shared",
                "-Dmain=strace_main",
                inc,
                main,
                "-o",
                str(BUILD_DIR / "strace_reader.so"),
                *link,
            ]
        )
        _run(["g++", *CXXFLAGS, inc, main, "-o", str(BUILD_DIR / "strace"), *link])
        (BUILD_DIR / "COMMIT").write_text(commit + "\n")
    return BUILD_DIR


class _Core:
    """ctypes bindings of coretrace's C API (stapi.h) and strace's reader."""

    CALLBACK = ctypes.CFUNCTYPE(
        ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_void_p
    )

    def __init__(self, folder: Path):
        self.api = ctypes.CDLL(str(folder / "coretrace_api.so"), mode=ctypes.RTLD_GLOBAL)
        reader = ctypes.CDLL(str(folder / "strace_reader.so"))
        self.libc = ctypes.CDLL(None)
        self.libc.fopen.restype = ctypes.c_void_p
        self.libc.fopen.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
        self.libc.fclose.argtypes = [ctypes.c_void_p]
        self.libc.fflush.argtypes = [ctypes.c_void_p]
        # bool read_system(FILE *fp, st_context_t cxt), C++ linkage (Itanium mangling).
        self.read_system = reader["_Z11read_systemP8_IO_FILEPv"]
        self.read_system.restype = ctypes.c_bool
        self.read_system.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        a = self.api
        a.st_create_context.restype = ctypes.c_void_p
        a.st_free_context.argtypes = [ctypes.c_void_p]
        a.st_sim_params.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int]
        a.st_sim_errors.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
        a.st_sim_run.argtypes = [ctypes.c_void_p, ctypes.c_uint, self.CALLBACK, ctypes.c_void_p]
        a.st_num_intersections.argtypes = [ctypes.c_void_p]
        a.st_num_messages.argtypes = [ctypes.c_void_p]
        a.st_message.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
        a.st_message.restype = ctypes.c_char_p
        for name in ("st_stagemap", "st_elementmap", "st_raynumbers"):
            getattr(a, name).argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        dp = ctypes.POINTER(ctypes.c_double)
        a.st_sun_stats.argtypes = [ctypes.c_void_p, dp, dp, dp, dp, ctypes.POINTER(ctypes.c_int)]
        self.callback = self.CALLBACK(lambda *_: 1)

    @contextlib.contextmanager
    def _quiet(self):
        """strace's reader prints what it reads to C's stdout: send it to /dev/null."""
        sys.stdout.flush()
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        try:
            yield
        finally:
            self.libc.fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)

    def messages(self, cxt) -> str:
        n = self.api.st_num_messages(cxt)
        return "; ".join(self.api.st_message(cxt, i).decode(errors="replace").strip() for i in range(n))

    def load(self, stinput: Path):
        cxt = ctypes.c_void_p(self.api.st_create_context())
        with _cwd(stinput.parent), self._quiet():
            fp = self.libc.fopen(str(stinput).encode(), b"r")
            if not fp:
                raise FileNotFoundError(stinput)
            ok = self.read_system(fp, cxt)
            self.libc.fclose(fp)
        if not ok:
            msg = self.messages(cxt)
            self.api.st_free_context(cxt)
            raise RuntimeError(f"SolTrace could not read {stinput}: {msg or 'see its output above'}")
        return cxt

    def run(self, cxt, rays: int, seed: int, *, sunshape: bool, errors: bool):
        a = self.api
        a.st_sim_params(cxt, rays, min(2**31 - 1, 100 * rays), 0)
        a.st_sim_errors(cxt, int(sunshape), int(errors))
        t0 = time.perf_counter()
        code = a.st_sim_run(cxt, seed, self.callback, None)
        seconds = time.perf_counter() - t0
        if code < 0:
            raise RuntimeError(f"SolTrace's trace failed: {self.messages(cxt)}")
        m = a.st_num_intersections(cxt)
        stage, element, ray = (np.zeros(m, np.int32) for _ in range(3))
        a.st_stagemap(cxt, stage.ctypes.data)
        a.st_elementmap(cxt, element.ctypes.data)
        a.st_raynumbers(cxt, ray.ctypes.data)
        d = [ctypes.c_double() for _ in range(4)]
        nsun = ctypes.c_int()
        a.st_sun_stats(cxt, *[ctypes.byref(v) for v in d], ctypes.byref(nsun))
        return stage, element, ray, nsun.value, seconds


@contextlib.contextmanager
def _cwd(folder: Path):
    old = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(old)


def _counts(stage, element, ray) -> tuple[int, int]:
    """(mirror rays, receiver rays): stage 1 hits not absorbed there (element > 0; SolTrace negates
    the element of an absorbed ray, 0 is a miss) and, of those, rays hitting a stage-2 element."""
    mirror = np.unique(ray[(stage == 1) & (element > 0)])
    receiver = np.unique(ray[(stage == 2) & (element != 0)])
    return int(mirror.size), int(np.isin(mirror, receiver, assume_unique=True).sum())


def trace_settings(stinput) -> tuple[int, int]:
    """``(rays, seed)`` of the file's ``TRACE`` line (troughscan's exports write one)."""
    for line in Path(stinput).read_text().splitlines():
        m = re.match(r"TRACE\tNRAY\t(\d+)\tNSUN\t\d+\tCPU\t\d+\tSEED\t(\d+)", line)
        if m:
            return int(m.group(1)), int(m.group(2))
    raise ValueError(f"{stinput} has no TRACE line: pass rays= and seed=")


_CORE: _Core | None = None


def trace(
    stinput,
    *,
    rays: int | None = None,
    seed: int | None = None,
    sunshape: bool = True,
    errors: bool = True,
    via: str = "library",
) -> SolTraceRun:
    """Trace ``stinput`` with SolTrace's core (see the module docstring). ``rays``/``seed`` default
    to the file's TRACE line; ``via="strace"`` runs SolTrace's command-line driver instead (its text
    output of every intersection limits it to small counts)."""
    global _CORE
    stinput = Path(stinput).resolve()
    folder = build()
    commit = (folder / "COMMIT").read_text().strip()
    if rays is None or seed is None:
        file_rays, file_seed = trace_settings(stinput)
        rays = file_rays if rays is None else rays
        seed = file_seed if seed is None else seed
    if via == "strace":
        t0 = time.perf_counter()
        cmd = [str(folder / "strace"), stinput.name, str(rays), str(min(2**31 - 1, 100 * rays)), str(seed)]
        _run([*cmd, str(int(sunshape)), str(int(errors)), "0"], cwd=stinput.parent)
        seconds = time.perf_counter() - t0
        out = stinput.with_name(stinput.name + ".rays")
        head = np.loadtxt(out, max_rows=1, skiprows=1)
        data = np.loadtxt(out, skiprows=3, usecols=(6, 7, 8), dtype=np.int64, ndmin=2)
        out.unlink()
        mirror, receiver = _counts(data[:, 0], data[:, 1], data[:, 2])
        nsun = int(head[4])
    elif via == "library":
        _CORE = _CORE or _Core(folder)
        mirror = receiver = nsun = 0
        seconds = 0.0
        done, batch = 0, 0
        while done < rays:
            n = min(BATCH, rays - done)
            cxt = _CORE.load(stinput)
            try:
                stage, element, ray, ns, dt = _CORE.run(cxt, n, seed + batch, sunshape=sunshape, errors=errors)
            finally:
                _CORE.api.st_free_context(cxt)
            m, r = _counts(stage, element, ray)
            mirror, receiver, nsun, seconds = mirror + m, receiver + r, nsun + ns, seconds + dt
            done, batch = done + n, batch + 1
    else:
        raise ValueError(f"via must be 'library' or 'strace', got {via!r}")
    gamma = receiver / mirror if mirror else float("nan")
    sigma = float(np.sqrt(gamma * (1 - gamma) / mirror)) if mirror else float("nan")
    return SolTraceRun(gamma, sigma, mirror, receiver, nsun, seconds, mirror / seconds, commit)


def trace_trough(
    *,
    aperture: float = 5.77,
    focal_length: float = 1.71,
    length: float = 12.0,
    receiver_diameter: float = 0.07,
    sun: str = "pillbox",
    sun_parameter: float = 4.65e-3,
    slope_error: float = 0.0,
    rays: int = 1_000_000,
    seed: int = 1,
) -> dict:
    """The design trough (m, rad) exported by ``troughscan.io.soltrace`` — one strip of the whole
    length, exact for the z-invariant design and SolTrace's fastest model of it — with a tube of the
    mirror's length on the focal line, traced; returns the :class:`SolTraceRun` fields as a dict
    plus ``rays`` (= ``mirror_rays``)."""
    import dataclasses

    from troughscan.io.soltrace import write_soltrace
    from troughscan.optics import MirrorOptics, OpticalSetup, Receiver, Sun
    from troughscan.surface.grid import DeviationGrid

    def zero(Y, Z):
        return np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y)

    grid = DeviationGrid.from_function(
        zero, focal_length=focal_length, aperture=aperture, length=length, spacing=0.05, label="design"
    )
    setup = OpticalSetup(
        sun=Sun(sun, sun_parameter),
        receiver=Receiver(diameter=receiver_diameter),
        mirror=MirrorOptics(slope_error=slope_error),
        incidence=0.0,
        tracking_error=0.0,
        rays=int(rays),
        seed=int(seed),
    )
    with tempfile.TemporaryDirectory(prefix="soltrace_trough_") as tmp:
        export = write_soltrace(Path(tmp) / "trough.stinput", grid, setup, strip_width=length)
        run = trace(export.stinput)
    return {**dataclasses.asdict(run), "rays": run.mirror_rays}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stinput")
    ap.add_argument("--rays", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--via", choices=("library", "strace"), default="library")
    args = ap.parse_args(argv)
    run = trace(args.stinput, rays=args.rays, seed=args.seed, via=args.via)
    print(
        f"SolTrace {run.commit[:10]}: γ = {run.intercept_factor:.5f} ± {run.sigma:.5f} "
        f"({run.receiver_rays}/{run.mirror_rays} mirror rays, {run.sun_rays} sun rays), "
        f"{run.seconds:.2f} s, {run.rays_per_second:.3g} rays/s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
