"""Old module paths of the flat layout (before the stage subpackages), kept importable for one
release: ``import troughscan.transforms`` gives ``troughscan.geometry.transforms`` with a
``DeprecationWarning`` naming the new path.

``troughscan.icp`` is not among them: it is the ICP function (``troughscan.registration.icp`` is
the module).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

MOVED = {
    "troughscan.transforms": "troughscan.geometry.transforms",
    "troughscan.mesh": "troughscan.geometry.mesh",
    "troughscan.kdtree": "troughscan.geometry.kdtree",
    "troughscan.parts": "troughscan.geometry.parts",
    "troughscan.loads": "troughscan.collector.loads",
    "troughscan.as_built": "troughscan.collector.as_built",
    "troughscan.scan": "troughscan.scanner.scan",
    "troughscan.campaign": "troughscan.scanner.campaign",
    "troughscan.simulate": "troughscan.scanner.simulate",
    "troughscan.deviation_maps": "troughscan.inspection.maps",
    "troughscan.focus_figures": "troughscan.focus.figures",
    "troughscan.study": "troughscan.report.study",
    "troughscan.report_study": "troughscan.report.study_report",
    "troughscan.config": "troughscan.report.config",
    "troughscan.paper": "troughscan.report.paper",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finder and loader of the old paths: the module object is the new module itself."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        new = MOVED[spec.name]
        warnings.warn(
            f"{spec.name} moved to {new}; the old path goes in the next release", DeprecationWarning, stacklevel=2
        )
        return importlib.import_module(new)

    def exec_module(self, module):
        """Nothing to run: the new module is already imported."""


def install() -> None:
    """Put the alias finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.append(_Alias())
