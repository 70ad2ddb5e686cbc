"""The focus stage (paper §4.1, Table 6): parabolas fitted to 5 cm strips of the aligned cloud,
the rear-face offset modelled, the focus displacement Δx with 1σ, and Figs. 14/15.

Collector frame; metres in code, millimetres in tables.
"""

from .figures import plot_delta_x, plot_strip, save_focus_figures
from .parabola import focus_correction, parabola_focus
from .strips import PAPER_STRIP_Z, strip_focus
from .table import FocusTable, StripFit

__all__ = [
    "FocusTable",
    "PAPER_STRIP_Z",
    "StripFit",
    "focus_correction",
    "parabola_focus",
    "plot_delta_x",
    "plot_strip",
    "save_focus_figures",
    "strip_focus",
]
