"""Progress bars for long steps: tqdm on stderr, silent unless asked for (library default)."""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def progress_bar(total: int, desc: str, enabled: bool):
    """Yield a callback ``update(done, total)``; draws a bar on stderr when ``enabled``."""
    if not enabled:
        yield lambda done, total: None
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="scan", leave=True, dynamic_ncols=True)

    def update(done: int, _total: int) -> None:
        bar.update(done - bar.n)

    try:
        yield update
    finally:
        bar.close()
