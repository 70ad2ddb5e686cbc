"""The measured surface: a non-parametric shape model of the reflector and the grid form in which a
surface reaches the optics and the exports.

- :func:`fit_surface` (:mod:`.fit`): the normal-deviation field d(y, z) of an aligned cloud as a
  reduced-rank Gaussian process on binned sufficient statistics (:mod:`.kernel`: the Matérn-5/2
  kernel, its Hilbert-space basis, the trend).
- :class:`SurfaceModel` (:mod:`.model`): deviation and slope-deviation maps with σ, posterior
  samples, :class:`DeviationGrid` (:mod:`.grid`) mean and samples for the ray tracer, focal length
  per strip from the surface, SDx/SDy statistics, save/load.
- :func:`write_outputs` (:mod:`.outputs`): the surface stage's folder (JSON, NPZ, figures).
"""

from .fit import fit_surface
from .grid import DeviationGrid
from .kernel import Basis, Kernel, MaternTerm
from .model import FocalLengths, SlopeDeviation, SurfaceModel
from .outputs import write_outputs

__all__ = [
    "Basis",
    "DeviationGrid",
    "FocalLengths",
    "Kernel",
    "MaternTerm",
    "SlopeDeviation",
    "SurfaceModel",
    "fit_surface",
    "write_outputs",
]
