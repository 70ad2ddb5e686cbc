"""Figures rendered in worker processes: the same files as in-process, a worker's exception reaches the
caller as itself, nothing half written, no worker left behind, and a user's script that forgot its
``if __name__ == "__main__":`` still gets its figures."""

import os
import pickle
import signal
import subprocess
import sys
import textwrap
import types

import numpy as np
import pytest

import troughscan
from troughscan.errors import ConvergenceError, FileFormatError, InputError, ResourceError
from troughscan.inspection.maps import deviation_map, deviation_map_jobs
from troughscan.io.figure_jobs import FigureJob, write_figures
from troughscan.io.figure_pool import FigurePool, FigureWriter
from troughscan.optics.outputs import _draw_strips


def _inspection_jobs():
    """The four inspection figures of a small synthetic shell (fixed seed) as jobs."""
    rng = np.random.default_rng(3)
    n = 20_000
    z, y = rng.uniform(-6, 6, n), rng.uniform(-2.885, 2.885, n)
    dev = rng.normal(0.0, 4e-3, n) + 3e-3 * np.sin(z)
    result = types.SimpleNamespace(deviation=dev, analyzed=np.ones(n, dtype=bool))
    return deviation_map_jobs(np.column_stack([y * y / 6.84, y, z]), result, uncertainty_mm=3.2, name="synthetic")


def _strip_job(k: int, file: str) -> FigureJob:
    z = np.linspace(-5.0, 5.0, 8)
    return FigureJob((file,), _draw_strips, (z, 0.95 + 0.001 * k * np.cos(z), 0.97, f"s{k}", None))


def _bad_job(file: str = "bad.png") -> FigureJob:
    """A job whose drawing raises InputError (a deviation per point missing)."""
    return FigureJob((file,), deviation_map, (np.zeros((3, 3)), np.zeros(2)))


def _gone(pid: int, wait: float = 10.0) -> bool:
    """True once no process ``pid`` exists (not even a zombie), within ``wait`` seconds."""
    import time

    end = time.monotonic() + wait
    while os.path.exists(f"/proc/{pid}"):
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_troughscan_errors_pickle_to_themselves():
    for exc in (
        InputError("points", "expected (N, 3)"),
        FileFormatError("a.e57", "truncated"),
        ResourceError("too big", needed_bytes=10, available_bytes=2),
        ConvergenceError("no overlap", iterations=7, fitness=0.1, inlier_rmse=0.02),
    ):
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and back.args == exc.args and back.__dict__ == exc.__dict__


@pytest.mark.parametrize("workers", [0, 2])
def test_pool_and_serial_write_the_same_files(tmp_path, workers):
    jobs = _inspection_jobs() + [_strip_job(k, f"strip{k}.png") for k in range(3)]
    for folder in ("serial", "pool"):
        (tmp_path / folder).mkdir()
    serial = write_figures(tmp_path / "serial", jobs)
    with FigurePool(workers) as pool:
        assert pool.parallel == (workers > 0)
        writer = FigureWriter(pool)
        paths = writer.add(tmp_path / "pool", jobs)
        assert [p.name for p in paths] == [p.name for p in serial]
        assert writer.finish() == paths
    assert _files(tmp_path / "pool") == _files(tmp_path / "serial")  # byte for byte, in any number of workers
    assert len(_files(tmp_path / "pool")) == 7


def test_a_workers_exception_reaches_the_caller_and_nothing_is_half_written(tmp_path):
    out = tmp_path / "figs"
    out.mkdir()
    with FigurePool(2) as pool:
        assert pool.parallel
        writer = FigureWriter(pool)
        writer.add(out, [_strip_job(1, "first.png"), _bad_job(), _strip_job(2, "after.png")])
        with pytest.raises(InputError, match="deviation_m") as info:
            writer.finish()
        assert info.value.argument == "deviation_m"  # the same exception, its attributes too
    assert sorted(p.name for p in out.iterdir()) == ["first.png"]  # before the failure: whole; none after


def test_leaving_on_an_error_stops_the_workers(tmp_path):
    with pytest.raises(RuntimeError, match="caller failed"):
        with FigurePool(2) as pool:
            for k in range(6):
                pool.submit(_strip_job(k, f"s{k}.png"))
            processes = list(pool._executor._processes.values())
            assert processes
            raise RuntimeError("caller failed")
    assert all(_gone(p.pid) for p in processes), processes  # terminated and reaped, not orphaned
    assert pool._executor is None


def test_a_dead_worker_s_job_is_rendered_here(tmp_path):
    pool = FigurePool(1)
    try:
        r = pool.submit(_strip_job(1, "a.png"))
        r.pngs()
        (worker,) = pool._executor._processes.values()
        late = pool.submit(_strip_job(2, "b.png"))
        worker.kill()
        worker.join()
        expected = _strip_job(2, "b.png").render()
        assert late.pngs() == expected  # rendered here once the worker was gone, the same bytes
        assert pool.submit(_strip_job(3, "c.png")).pngs() == _strip_job(3, "c.png").render()
    finally:
        pool.close()


def test_a_closed_pool_renders_here(tmp_path):
    pool = FigurePool(1)
    queued = [pool.submit(_strip_job(k, f"{k}.png")) for k in range(4)]
    pool.close(cancel=True)
    assert [r.pngs() for r in queued] == [_strip_job(k, f"{k}.png").render() for k in range(4)]
    assert not pool.parallel and pool.submit(_strip_job(9, "9.png")).pngs() == _strip_job(9, "9.png").render()


@pytest.mark.parametrize("workers", [-1, 1.5, True, "2"])
def test_worker_count_is_checked(workers):
    with pytest.raises(InputError, match="workers"):
        FigurePool(workers)


@pytest.mark.parametrize("guarded", [True, False])
def test_a_users_script_gets_its_figures_with_or_without_a_main_guard(tmp_path, guarded):
    """spawn imports the main script in each worker: without the guard each worker, reaching the
    script's pool, leaves at once and quietly, and the caller renders the figures itself (the same
    files, no hang) after one warning naming the missing guard: no worker's traceback."""
    body = textwrap.dedent(
        f"""
        import sys
        sys.path[:0] = [{os.path.dirname(__file__)!r}, {os.path.dirname(os.path.dirname(troughscan.__file__))!r}]
        from test_figure_pool import _strip_job
        from troughscan.io.figure_pool import FigurePool, FigureWriter
        with FigurePool(2) as pool:
            writer = FigureWriter(pool)
            writer.add({str(tmp_path)!r}, [_strip_job(k, f"s{{k}}.png") for k in range(3)])
            writer.finish()
        print("done")
        """
    )
    if guarded:
        body = "def main():\n" + textwrap.indent(body, "    ") + "\nif __name__ == '__main__':\n    main()\n"
    script = tmp_path / "user_script.py"
    script.write_text(body)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.count("done") == 1  # the script's work ran once, in the caller
    assert "Traceback" not in r.stderr and "bootstrapping" not in r.stderr, r.stderr[-3000:]
    assert r.stderr.count("RuntimeWarning") == (0 if guarded else 1), r.stderr[-3000:]
    if not guarded:
        assert "if __name__" in r.stderr and "rendering the figures in this process" in r.stderr
    for k in range(3):
        assert (tmp_path / f"s{k}.png").read_bytes() == _strip_job(k, "x").render()[0]


def test_a_run_folder_whose_figure_fails_is_absent_and_its_workers_gone(tmp_path):
    from troughscan.io.run_folder import RunFolder

    out = tmp_path / "run"
    with pytest.raises(InputError, match="deviation_m"):
        with RunFolder(out, command="demo") as run, FigurePool(2) as pool:
            processes = list(pool._executor._processes.values())
            writer = FigureWriter(pool)
            writer.add(run.path, [_strip_job(1, "a.png"), _bad_job(), _strip_job(2, "b.png")])
            (run.path / "results.json").write_text("{}")
            writer.finish()
    assert not out.exists() and list(tmp_path.iterdir()) == []  # no folder, no .partial, no lock left
    assert all(_gone(p.pid) for p in processes)


def test_a_rendering_pickles_with_its_bytes():
    job = _strip_job(4, "s.png")
    with FigurePool(1) as pool:
        back = pickle.loads(pickle.dumps(pool.submit(job)))
    assert back.pngs() == job.render()


def test_ctrl_c_stops_the_caller_and_its_workers_quietly(tmp_path):
    """Ctrl-C reaches the whole process group: the caller stops on KeyboardInterrupt and leaves
    no worker behind; the workers print no traceback of their own."""
    import signal
    import time

    script = tmp_path / "interrupted.py"
    script.write_text(
        textwrap.dedent(
            f"""
            import faulthandler, sys, time
            sys.path[:0] = [{os.path.dirname(__file__)!r}, {os.path.dirname(os.path.dirname(troughscan.__file__))!r}]
            from test_figure_pool import _strip_job
            from troughscan.io.figure_pool import FigurePool
            if __name__ == "__main__":
                with FigurePool(2) as pool:
                    pool.submit(_strip_job(1, "a.png")).pngs()
                    print(*[p.pid for p in pool._executor._processes.values()], flush=True)
                    # (a hang after the Ctrl-C shows where: every thread's stack on stderr, then exit)
                    faulthandler.dump_traceback_later(40, exit=True)
                    time.sleep(120)
            """
        )
    )
    # (a job started in the background by a non-interactive shell, as a CI runner may start this suite,
    # inherits Ctrl-C ignored, and Python keeps it so: the script starts with it as a terminal gives it)
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        pids = [int(v) for v in proc.stdout.readline().split()]
        assert len(pids) == 2
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0 and err.count("KeyboardInterrupt") == 1, err
    assert all(_gone(pid) for pid in pids)


def test_without_processes_the_figures_are_rendered_here(tmp_path, monkeypatch):
    import troughscan.io.figure_pool as figure_pool

    def unavailable(*args, **kwargs):
        raise PermissionError("no /dev/shm for the pool's semaphores")  # as in some sandboxes

    monkeypatch.setattr(figure_pool, "ProcessPoolExecutor", unavailable)
    with FigurePool(2) as pool:
        assert not pool.parallel and pool.workers == 0
        writer = FigureWriter(pool)
        paths = writer.add(tmp_path, [_strip_job(1, "a.png")])
        assert writer.finish() == paths and paths[0].read_bytes() == _strip_job(1, "a.png").render()[0]


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads /proc")
def test_workers_are_born_ignoring_ctrl_c():
    """No window between a worker's start and its initializer in which Ctrl-C would print its traceback."""
    from troughscan.io.figure_pool import FigurePool

    with FigurePool(2) as pool:
        if not pool.parallel:
            pytest.skip("no processes here")
        for p in list(pool._executor._processes.values()):
            status = open(f"/proc/{p.pid}/status").read()
            ignored = int(next(v for v in status.splitlines() if v.startswith("SigIgn")).split()[1], 16)
            assert ignored & (1 << (signal.SIGINT - 1))
