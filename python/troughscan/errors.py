"""The troughscan exception hierarchy.

Every error raised on bad input is a :class:`TroughscanError`; most are also a built-in
``ValueError`` so that generic callers can catch them as such.
"""

from __future__ import annotations


class TroughscanError(Exception):
    """Base class of every exception troughscan raises on purpose.

    Every one pickles to itself (type, message and attributes), so that an error raised in a worker
    process (:mod:`troughscan.io.figure_pool`) reaches the caller as the same exception."""

    def __reduce__(self):
        return _restore, (type(self), self.args, self.__dict__.copy())


def _restore(cls, args: tuple, state: dict) -> TroughscanError:
    """The exception ``cls`` with its ``args`` and attributes ``state``, without calling its
    ``__init__`` (whose parameters are not its ``args``)."""
    exc = BaseException.__new__(cls, *args)  # (MemoryError.__new__ refuses a subclass here)
    exc.args = args
    exc.__dict__.update(state)
    return exc


class InputError(TroughscanError, ValueError):
    """An argument has the wrong shape, dtype, range, or contains NaN/inf.

    Attributes
    ----------
    argument : str
        The name of the offending argument.
    """

    def __init__(self, argument: str, message: str):
        self.argument = argument
        super().__init__(f"{argument}: {message}")


class MeshError(InputError):
    """A mesh is empty, degenerate or inconsistent."""


class ResourceError(TroughscanError, MemoryError):
    """An operation would need more memory (or another resource) than is available.

    Raised instead of letting an allocation sized from user input abort the interpreter;
    the message says what was asked for, e.g. ``"KdTree.query: k=10**9 neighbours of 1000
    points needs 160 GB, 12.3 GB available"``. Also a built-in ``MemoryError`` so that
    generic callers can catch it as such.

    Attributes
    ----------
    needed_bytes : int or None
        Bytes the operation would have allocated, when known.
    available_bytes : int or None
        Bytes available at the time of the request, when known.
    """

    def __init__(self, message: str, *, needed_bytes: int | None = None, available_bytes: int | None = None):
        self.needed_bytes = needed_bytes
        self.available_bytes = available_bytes
        super().__init__(message)


class InternalError(TroughscanError, RuntimeError):
    """A bug in troughscan itself: a Rust kernel failed an internal check (a panic) on this input.

    Raised instead of letting the panic reach Python as pyo3's ``PanicException`` (a
    ``BaseException``). The message names the call; please report it with the input that caused it.
    """


class ConvergenceError(TroughscanError):
    """An iterative solver did not converge to a trustworthy answer.

    Attributes
    ----------
    iterations : int
        Iterations run before giving up.
    fitness : float
        Fraction of points with a correspondence at the last iteration (0..1).
    inlier_rmse : float
        RMS of the inlier residuals at the last iteration (m).
    reason : str
        The message without the solver summary the text ends with.
    """

    def __init__(
        self, message: str, *, iterations: int = 0, fitness: float = float("nan"), inlier_rmse: float = float("nan")
    ):
        self.reason = message
        self.iterations = iterations
        self.fitness = fitness
        self.inlier_rmse = inlier_rmse
        super().__init__(f"{message} (iterations={iterations}, fitness={fitness:.4g}, inlier_rmse={inlier_rmse:.4g} m)")


class FileFormatError(TroughscanError, ValueError):
    """A file cannot be read or written: truncated, corrupt, wrong format, missing fields.

    Attributes
    ----------
    path : str
        The file concerned.
    """

    def __init__(self, path, message: str):
        self.path = str(path)
        super().__init__(f"{self.path}: {message}")
