"""Scans stored in the background while the next is simulated (troughscan.scanner.handoff): in order, one
at a time, at most two scans alive, the store's exception raised as it was, nothing stored after a
failure, and a failed `troughscan simulate` leaves no files."""

from __future__ import annotations

import threading
import time
import weakref

import pytest

import troughscan as ts
from troughscan.scanner import Scanner
from troughscan.scanner.handoff import StoreHandoff


class Recording:
    """A store that records what it was given, from which thread, and whether an earlier scan is alive."""

    def __init__(self, delay=0.0, fail_at=None):
        self.delay, self.fail_at = delay, fail_at
        self.names, self.threads, self.earlier_alive = [], [], []
        self._refs = []
        self.busy = False

    def append(self, scan):
        self.busy = True
        try:
            self.earlier_alive.append(sum(r() is not None for r in self._refs))
            self._refs.append(weakref.ref(scan))
            self.threads.append(threading.current_thread())
            time.sleep(self.delay)
            if self.fail_at is not None and len(self.names) == self.fail_at:
                raise OSError(28, "No space left on device")
            self.names.append(scan.name)
        finally:
            self.busy = False


class Item:
    def __init__(self, name):
        self.name = name


def test_scans_are_stored_in_order_in_one_background_thread_and_progress_counts_stored_ones():
    store, seen = Recording(delay=0.01), []
    with StoreHandoff(store, lambda done, total: seen.append((done, total, store.busy)), 4) as h:
        for k in range(4):
            h.put(Item(f"s{k}"))
        h.finish()
    assert store.names == ["s0", "s1", "s2", "s3"]
    assert len(set(store.threads)) == 1 and store.threads[0] is not threading.current_thread()
    # progress after each scan is stored, from the handing thread, never while a scan is being stored
    assert seen == [(1, 4, False), (2, 4, False), (3, 4, False), (4, 4, False)]


def test_the_stores_exception_surfaces_as_raised_and_nothing_is_stored_after_it():
    store = Recording(fail_at=1)
    with pytest.raises(OSError, match="No space left") as e, StoreHandoff(store) as h:
        for k in range(5):
            h.put(Item(f"s{k}"))
        h.finish()
    assert e.value.errno == 28
    # s1 failed; s2 was handed over only after s1 was done, so the exception stopped the campaign there
    assert store.names == ["s0"] and len(store.threads) == 2


def test_a_failure_while_handing_over_waits_for_the_scan_being_stored():
    store = Recording(delay=0.2)
    with pytest.raises(KeyboardInterrupt), StoreHandoff(store) as h:
        h.put(Item("s0"))
        raise KeyboardInterrupt
    # when the exception leaves the block, the scan is stored and no thread writes any more
    assert store.names == ["s0"] and not store.busy


def test_a_streamed_campaign_keeps_no_earlier_scan_alive_while_one_is_stored():
    store = Recording()
    camp_scans = ts.simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), stations=[0, 1, 2, 3], store=store)
    assert camp_scans.scans is store and store.names == ["scan_01", "scan_02", "scan_03", "scan_04"]
    # while scan k is stored only scan k + 1 is being made: no earlier scan is still referenced
    assert store.earlier_alive == [0, 0, 0, 0]


def test_a_streamed_campaign_raises_the_stores_error_and_stops():
    store = Recording(fail_at=1)
    with pytest.raises(OSError, match="No space left"):
        ts.simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), stations=[0, 1, 2, 3], store=store)
    assert store.names == ["scan_01"] and len(store.threads) == 2


def test_a_simulate_run_whose_writer_fails_leaves_no_files(tmp_path, monkeypatch, capsys):
    from troughscan.cli import main
    from troughscan.io import scans as scans_io

    real, calls = scans_io.write_scans, []

    def failing(path, scans, **kw):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real(path, scans, **kw)

    monkeypatch.setattr(scans_io, "write_scans", failing)
    out = tmp_path / "sim"
    assert main(["simulate", "--out", str(out), "--resolution", "32", "--quiet"]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert len(calls) == 3  # the failure stopped the run: no scan was written after it
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no folder, no .partial sibling, no lock
