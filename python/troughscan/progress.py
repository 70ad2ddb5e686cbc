"""Progress bars for long steps: tqdm on stderr, silent unless asked for (library default)."""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def progress_bar(total: int, desc: str, enabled: bool, unit: str = "scan"):
    """Yield a callback ``update(done, total)``; draws a bar on stderr when ``enabled``.

    The callback accepts a changed ``total`` (a stage that learns its step count late)."""
    if not enabled:
        yield lambda done, total: None
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, leave=True, dynamic_ncols=True)

    def update(done: int, total_now: int) -> None:
        if total_now != bar.total:
            bar.total = total_now
        bar.update(done - bar.n)

    try:
        yield update
    finally:
        bar.close()
