"""The measured surface: a non-parametric shape model of the reflector and the grid form in which a
surface reaches the optics and the exports."""

from .grid import DeviationGrid

__all__ = ["DeviationGrid"]
