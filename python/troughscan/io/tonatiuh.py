"""Export a measured trough to Tonatiuh++ (github.com/CST-Modelling-Tools/TonatiuhPP): a scene
``.tnhpp`` (sun, mirror, receiver tube, materials) with the mirror as a triangulated Wavefront OBJ
carrying per-vertex normals, and a ``.tnhpps`` script that traces it (issue 14, item 4).

The mirror's vertices and normals are exactly the grid's surface points and normals at its nodes
(:meth:`~troughscan.surface.DeviationGrid.points_and_normals`): Tonatiuh++ interpolates the
normals across each triangle (Phong), so the measured slopes reach its tracer, not only the
facets'. The rest of the system is the optics stage's optical setup (sun, receiver, mirror optics,
sun direction, rays, seed; checked by ``_export_common.check_setup``).

Format conventions this module relies on (from Tonatiuh++'s sources and examples: ``TSceneKit``,
``SunPosition``, ``SunShapePillbox``, the ``SunGaussian``/``SunBuie`` plugins, ``ShapeMesh``,
``Triangle``, ``MaterialSpecular``, ``ShapeCylinder``, ``ProfileBox``, ``TTransform``;
``examples/surfaces/meshes/Mesh.tnhpp``, ``examples/trackers/troughs/*.tnhpp``):

- **Scene file.** Open Inventor 2.1 ASCII (``#Inventor V2.1 ascii``; nodes ``Type { field value
  … }``, ``DEF name`` before a node names it; the ``fields [ SFDouble … ]`` declaration lets a
  reader without the plugin parse the node), neither JSON nor XML. Root ``TSceneKit`` (``version
  "2020"``) with ``world`` (a ``WorldKit`` holding the ``SunKit``) and ``group`` (the scene tree of
  ``TSeparatorKit`` nodes, each a ``transform`` ``TTransform`` and a ``group`` of children, leaves
  ``TShapeKit`` with ``shapeRT``, ``profileRT``, ``materialRT`` and the display ``material``).
- **Frame and units.** Tonatiuh++'s world is x east, y north, z up (``SunPosition``: azimuth γ
  from +y toward +x, elevation α, sun vector ``(sin γ cos α, cos γ cos α, sin α)``). The export maps
  the collector frame as SolTrace's does, ``(X, Y, Z) = (y, z, x)``: the optical axis up, the
  collector along north. Lengths in metres; angles of the materials and suns in **radians**
  (``thetaMax``, ``sigma``, ``slope``); ``TTransform`` rotations as axis and angle in **degrees**;
  ``ProfileBox.uSize 360d`` (a ``d`` suffix is degrees).
- **Sun.** ``SunPosition`` azimuth/elevation (degrees) of the exported sun direction, irradiance
  1000 W/m²; shape ``SunShapePillbox`` (``thetaMax`` half-angle), ``SunGaussian`` (``sigma``: σ per
  axis, its pdf ∝ exp(−θ²/2σ²) sin θ) or ``SunBuie`` (``csr``: the aureole's energy share, which it
  maps back to Buie's χ by a fitted polynomial; written as
  :func:`~troughscan.optics.sun.buie_energy_csr` of the system's χ). The sun's aperture covers
  every shape, so the tube shades the mirror in Tonatiuh++ (D/W ≈ 1.2 % of the aperture for the
  prototype), unlike the SolTrace export; account for it when comparing γ.
- **Mirror.** ``ShapeMesh { file "NAME.obj" }``: read with tinyobjloader (float32 coordinates:
  ≤ 0.4 µm at the prototype's 6 m), every face must be a triangle (Tonatiuh++ uses the first three
  vertices of a face) with a normal index per vertex (``f v//vn``); the file is looked up beside
  the scene. Material ``MaterialSpecular`` (``reflectivity``, ``distribution Gaussian``, ``slope``:
  σ per axis on the normal, as SolTrace). It has no specularity error: a specularity σ_p on the
  reflected ray is folded into the slope σ as ``sqrt(σ_s² + (σ_p/2)²)`` (the reflected ray's
  deviation is 2σ_s from the slope; both Gaussian, independent, per axis). Faces wind
  counter-clockwise seen from the focus.
- **Receiver.** ``ShapeCylinder`` is the unit-radius cylinder ``(cos u, sin u, v)`` about local z;
  ``TTransform`` scales it by the tube radius across, rotates its axis onto +Y (about X by 90°)
  and translates it to ``(y_r, z_mid, x_r)``; ``ProfileBox`` ``uSize 360d`` (the whole tube) and
  ``vSize`` = its length. Material ``MaterialAbsorber``.
- **Trace settings.** The scene file holds none; the ``.tnhpps`` script (Tonatiuh++'s JavaScript:
  ``tn.fileOpen``, ``tn.FindInterception(url, rays)``) opens the scene, traces ``rays`` rays and
  prints the power on the receiver's front (outer) side and its share of the sun's power on the
  projected aperture. Tonatiuh++'s random generator takes no seed from a script.

What was verified here: the files follow the sources and examples above, the scene parses as Open
Inventor ASCII into the documented tree and the OBJ reproduces the grid (tests); Tonatiuh++ itself
(Qt, Coin3D) was not built or run here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..optics.sun import buie_energy_csr
from ._atomic import write_text_atomic
from ._export_common import check_setup, receiver_line, sun_direction

__all__ = ["TonatiuhExport", "write_tonatiuh"]

#: Node names of the exported tree (URLs ``//Node/troughscan/Mirror/Shape`` …).
ROOT, MIRROR, RECEIVER = "troughscan", "Mirror", "Receiver"
IRRADIANCE = 1000.0


@dataclass(frozen=True)
class TonatiuhExport:
    """What :func:`write_tonatiuh` wrote: the scene, its mesh and its script.

    Attributes
    ----------
    scene, mesh, script : Path
        ``.tnhpp``, ``.obj`` beside it, ``.tnhpps`` beside it.
    vertices, triangles : int
        Mesh size.
    """

    scene: Path
    mesh: Path
    script: Path
    vertices: int
    triangles: int


def _grid(grid):
    from ..surface.grid import DeviationGrid

    if not isinstance(grid, DeviationGrid):
        raise InputError("grid", f"expected a DeviationGrid, got {type(grid).__name__}")
    return grid


def _to_tonatiuh(v: np.ndarray) -> np.ndarray:
    """Collector-frame points or vectors ``(..., 3)`` in Tonatiuh++'s world ``(X, Y, Z) = (y, z, x)``."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 2], v[..., 0]], axis=-1)


def _num(v: float) -> str:
    return format(float(v), ".10g")


def obj_text(grid) -> tuple[str, int, int]:
    """The mirror as OBJ text in Tonatiuh++'s frame: one vertex and one normal per grid node
    (``(i, j)`` → index ``i·nz + j + 1``), two counter-clockwise triangles per cell; returns
    ``(text, vertices, triangles)``."""
    grid = _grid(grid)
    S, N = grid.points_and_normals()
    ny, nz = grid.y.size, grid.z.size
    V = _to_tonatiuh(S).reshape(-1, 3)
    VN = _to_tonatiuh(N).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(ny - 1), np.arange(nz - 1), indexing="ij")
    a = (i * nz + j).ravel() + 1
    b = ((i + 1) * nz + j).ravel() + 1
    c = ((i + 1) * nz + j + 1).ravel() + 1
    d = (i * nz + j + 1).ravel() + 1
    # (a, b, c): +X then +X+Y seen from +Z (the focus side) is counter-clockwise.
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    lines = [
        f"# troughscan mirror: {grid.label or 'surface'}; collector frame as (X, Y, Z) = (y, z, x), metres",
        f"# {ny} x {nz} grid nodes (vertex and normal per node), {len(tri)} triangles",
        "o mirror",
    ]
    lines += [f"v {_num(x)} {_num(y)} {_num(z)}" for x, y, z in V]
    lines += [f"vn {_num(x)} {_num(y)} {_num(z)}" for x, y, z in VN]
    lines += [f"f {p}//{p} {q}//{q} {r}//{r}" for p, q, r in tri]
    return "\n".join(lines) + "\n", len(V), len(tri)


def _sun_shape(setup, pad: str) -> list[str]:
    shape, parameter = setup.sun.shape, setup.sun.parameter
    if shape == "pillbox":
        head, fields, value = "SunShapePillbox", "SFDouble thetaMax", f"thetaMax {_num(parameter)}"
    elif shape == "gaussian":
        head, fields, value = "SunGaussian", "SFDouble sigma", f"sigma {_num(parameter)}"
    else:
        head, fields, value = "SunBuie", "SFDouble csr", f"csr {_num(buie_energy_csr(parameter))}"
    return [f"{pad}{head} {{", f"{pad}  fields [ {fields} ]", f"{pad}  {value}", f"{pad}}}"]


def _sun_angles(setup) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of the sun direction in Tonatiuh++'s frame."""
    s = _to_tonatiuh(sun_direction(setup))
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, s[2]))))
    azimuth = math.degrees(math.atan2(s[0], s[1])) if math.hypot(s[0], s[1]) > 1e-15 else 0.0
    return azimuth % 360.0, elevation


def _shape_kit(pad: str, shape: list[str], profile: list[str], material: list[str], colour: str) -> list[str]:
    p = pad
    out = [f"{p}DEF Shape TShapeKit {{", f"{p}  shapeRT"]
    out += [f"{p}  {line}" for line in shape]
    out += [f"{p}  profileRT"] + [f"{p}  {line}" for line in profile]
    out += [f"{p}  materialRT"] + [f"{p}  {line}" for line in material]
    out += [f"{p}  material", f"{p}  MaterialGL {{", f"{p}    diffuseColor {colour}", f"{p}  }}", f"{p}}}"]
    return out


def _separator(pad: str, name: str, transform: list[str], children: list[str]) -> list[str]:
    p = pad
    out = [f"{p}DEF {name} TSeparatorKit {{", f"{p}  transform", f"{p}  TTransform {{"]
    out += [f"{p}    {line}" for line in transform]
    out += [f"{p}  }}", f"{p}  group", f"{p}  Group {{"]
    out += children
    out += [f"{p}  }}", f"{p}}}"]
    return out


def write_tonatiuh(path, grid, setup, *, inputs=()) -> TonatiuhExport:
    """Write ``grid`` with ``setup`` (the optics stage's ``OpticalSetup``) as a Tonatiuh++ scene:
    ``path`` (``.tnhpp``), ``<stem>.obj`` (the mirror) and ``<stem>.tnhpps`` (the trace script)
    beside it (conventions in the module docstring). Each file is written atomically, the scene
    last, never over one of ``inputs``."""
    grid = _grid(grid)
    setup = check_setup(setup)
    path = Path(path)
    if path.suffix.lower() != ".tnhpp":
        raise InputError("path", f"a Tonatiuh++ scene file ends in .tnhpp, got {path.name!r}")
    if path.is_dir():
        raise InputError("path", f"{path} is a directory")
    inputs = tuple(inputs)
    mesh_path = path.with_suffix(".obj")
    script_path = path.with_suffix(".tnhpps")
    obj, n_vertices, n_triangles = obj_text(grid)

    z0, z1 = float(grid.z[0]), float(grid.z[-1])
    tube = receiver_line(setup, grid)
    radius, length = tube.radius, tube.length
    centre = _to_tonatiuh(np.array([tube.x, tube.y, tube.z_mid]))
    slope = math.hypot(setup.mirror.slope_error, setup.mirror.specularity_error / 2)
    azimuth, elevation = _sun_angles(setup)

    pad = " " * 10  # inside TSceneKit > Node > Group > troughscan > Group
    mirror = _separator(
        pad,
        MIRROR,
        [],
        _shape_kit(
            pad + "    ",
            ["ShapeMesh {", f'  file "{mesh_path.name}"', "}"],
            ["ProfileBox {", "}"],
            [
                "MaterialSpecular {",
                f"  reflectivity {_num(setup.mirror.reflectivity)}",
                "  distribution Gaussian",
                f"  slope {_num(slope)}",
                "}",
            ],
            "0.65 0.72 0.79",
        ),
    )
    receiver = _separator(
        pad,
        RECEIVER,
        [
            f"translation {_num(centre[0])} {_num(centre[1])} {_num(centre[2])}",
            "rotation 1 0 0  90",
            f"scale {_num(radius)} {_num(radius)} 1",
        ],
        _shape_kit(
            pad + "    ",
            ["ShapeCylinder {", "}"],
            ["ProfileBox {", "  uSize 360d", f"  vSize {_num(length)}", "}"],
            ["MaterialAbsorber {", "}"],
            "0.2 0.2 0.2",
        ),
    )
    root = _separator("      ", ROOT, [], mirror + receiver)
    lines = [
        "#Inventor V2.1 ascii",
        "",
        f"# troughscan export of {grid.label or 'a surface'}: collector frame as (X, Y, Z) = (y, z, x), metres",
        "",
        "TSceneKit {",
        '  version "2020"',
        "  world",
        "  DEF World WorldKit {",
        "    sun",
        "    DEF Sun SunKit {",
        "      position",
        "      SunPosition {",
        f"        azimuth {_num(azimuth)}",
        f"        elevation {_num(elevation)}",
        f"        irradiance {_num(IRRADIANCE)}",
        "      }",
        "      shape",
        *_sun_shape(setup, "      "),
        "      aperture",
        "      SunAperture {",
        '        disabledNodes ""',
        "      }",
        "    }",
        "  }",
        "  group",
        "  DEF Node TSeparatorKit {",
        "    transform",
        "    TTransform {",
        "    }",
        "    group",
        "    Group {",
        *root,
        "    }",
        "  }",
        "}",
    ]
    # Projected aperture seen by the sun: the aperture plane's area times cos of the sun's angle
    # from the optical axis.
    width = float(grid.y[-1] - grid.y[0])
    projected = width * (z1 - z0) * float(sun_direction(setup)[0])
    script = "\n".join(
        [
            f"// troughscan: trace {path.name} ({setup.rays} rays) in Tonatiuh++ and print the receiver's share",
            f'tn.fileOpen("{path.name}");',
            f"var rays = {setup.rays};",
            f'var w = tn.FindInterception("//Node/{ROOT}/{RECEIVER}/Shape", rays);',
            f"var wSun = {_num(IRRADIANCE)}*{_num(projected)}; // irradiance [W/m2] * projected aperture [m2]",
            'print("receiver power [W]: " + w);',
            "// reflectivity * intercept factor * (1 - the tube's shadow on the mirror)",
            'print("receiver / sun on the aperture: " + w/wSun);',
        ]
    )
    write_text_atomic(mesh_path, obj, inputs=inputs)
    write_text_atomic(script_path, script + "\n", inputs=inputs)
    write_text_atomic(path, "\n".join(lines) + "\n", inputs=inputs)
    return TonatiuhExport(path, mesh_path, script_path, n_vertices, n_triangles)
