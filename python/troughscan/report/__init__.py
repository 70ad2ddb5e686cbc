"""The report stage: the reference study run end to end (study), the simulated truth beside what
was recovered (truth), the HTML report (html, study_report), the study configuration (config), and
the paper's published tables (paper).

``report.paper`` is imported by earlier stages (the simulated prototype's as-built shape follows
the paper's Table 6), so this package loads its heavier modules only when one of their names is
asked for.
"""

from importlib import import_module

_EXPORTS = {
    "StudyConfig": "config",
    "HtmlReport": "html",
    "report_from_outputs": "html",
    "CaseResult": "study",
    "StudyResult": "study",
    "run_case": "study",
    "run_study": "study",
    "known_truth": "truth",
    "write_study_report": "study_report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
