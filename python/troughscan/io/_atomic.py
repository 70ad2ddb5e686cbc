"""Atomic output: write to a temporary file beside the target, then rename over it."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from ..errors import InputError


@contextlib.contextmanager
def atomic_path(path, *, inputs=()):
    """Yield a temporary path in the target's directory; on success rename it to ``path``.

    Refuses to write over any of ``inputs`` (files the caller read), so an input is never
    overwritten (:class:`~troughscan.errors.InputError` naming ``path``).
    """
    path = Path(path)
    for inp in inputs:
        try:
            if Path(inp).resolve() == path.resolve():
                raise InputError("path", f"refusing to overwrite an input file ({path})")
        except OSError:
            pass
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text_atomic(path, text: str, *, inputs=()) -> None:
    """Write a UTF-8 text file atomically, never over one of ``inputs``."""
    with atomic_path(path, inputs=inputs) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
