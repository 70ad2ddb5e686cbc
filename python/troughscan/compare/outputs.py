"""The compare stage's files: ``compare.json``, ``changes.ply`` (the core points with the change,
its LoD95 and significance as scalar fields, for CloudCompare), the maps of change and of
significant change, and the twist θ(z) plot (figures by :mod:`troughscan.io.figures`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io._atomic import write_text_atomic
from ..io.figures import new_figure, save_png, set_title, titled
from ..io.ply import write_points_ply
from ..surface.outputs import _finite, _map

__all__ = ["FILES", "save_change_maps", "save_twist_figure", "write_outputs"]

#: The files :func:`write_outputs` writes (key → name).
FILES = {
    "json": "compare.json",
    "ply": "changes.ply",
    "change_map": "compare_change.png",
    "significant_map": "compare_significant.png",
    "twist": "compare_twist.png",
}


def save_change_maps(result, out_dir, *, name: str = "") -> dict[str, Path]:
    """The change map and the significant-change map (mm, ±the 99th percentile of |change|)."""
    out_dir = Path(out_dir)
    g = result.grid
    change = 1e3 * result.as_map(result.change)
    finite = change[np.isfinite(change)]
    lim = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
    lim = max(lim, 0.1)
    paths = {}
    for key, field, title in (
        ("change_map", change, "change B − A along the design normal"),
        (
            "significant_map",
            np.where(result.as_map(result.significant), change, np.nan),
            f"significant change (|change| > LoD95; {100 * np.mean(result.significant[result.valid]):.1f} % "
            "of the core points)"
            if result.valid.any()
            else "significant change",
        ),
    ):
        fig = new_figure(9.0, 4.0)
        ax = fig.add_subplot(1, 1, 1)
        _map(ax, g.y, g.z, field, "change (mm)", "RdBu_r", -lim, lim)
        set_title(ax, titled(name, title), fontsize=9)
        fig.tight_layout()
        paths[key] = save_png(fig, out_dir / FILES[key])
    return paths


def save_twist_figure(result, path, *, name: str = "", planted=None) -> Path:
    """θ(z) of the strips with 1σ bars and the fitted line (mrad); ``planted``: ``(z, θ)`` (m, rad)
    drawn beside it, shifted by a constant to the fit at z = 0 (a rigid best-fit absorbs a constant
    rotation, not a rate)."""
    tw = result.twist
    fig = new_figure(8.0, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    ax.errorbar(tw.z, 1e3 * tw.theta, yerr=1e3 * tw.theta_sigma, fmt="o", ms=3, lw=0.8, label="strip θ ± 1σ")
    if np.isfinite(tw.rate) and tw.z.size:
        zz = np.array([tw.z.min(), tw.z.max()])
        ax.plot(
            zz,
            1e3 * (tw.theta0 + tw.rate * zz),
            "-",
            label=f"fit: {1e3 * tw.rate:.4f} ± {1e3 * tw.rate_sigma:.4f} mrad/m",
        )
    if planted is not None:
        pz, pt = (np.asarray(v, dtype=float) for v in planted)
        shift = tw.theta0 - np.interp(0.0, pz, pt) if np.isfinite(tw.theta0) else 0.0
        ax.plot(pz, 1e3 * (pt + shift), "k--", lw=1.0, label="planted (shifted to the fit at z = 0)")
    ax.set_xlabel("z along the collector (m)")
    ax.set_ylabel("rotation θ about z (mrad)")
    set_title(ax, titled(name, "twist of the strips, B − A"), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)


def write_outputs(folder, result, *, figures: bool = True, name: str = "", planted_twist=None) -> dict[str, Path]:
    """Write the stage's files into ``folder`` (created); returns ``{key: path}`` (:data:`FILES`)."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / FILES["json"], "ply": out / FILES["ply"]}
    write_text_atomic(paths["json"], json.dumps(_finite(result.to_dict()), indent=1, allow_nan=False) + "\n")
    core, _ = result.grid.points_and_normals()
    write_points_ply(
        paths["ply"],
        core,
        {
            "change": result.change,
            "change_mm": 1e3 * result.change,
            "lod95": result.lod95,
            "lod95_mm": 1e3 * result.lod95,
            "significant": result.significant.astype(np.uint8),
            "count_a": result.a.count.astype(np.int32),
            "count_b": result.b.count.astype(np.int32),
        },
        comments=["troughscan compare: core points on the design surface, collector frame (m); change = B - A"],
    )
    if figures:
        paths.update(save_change_maps(result, out, name=name))
        paths["twist"] = save_twist_figure(result, out / FILES["twist"], name=name, planted=planted_twist)
    return paths
