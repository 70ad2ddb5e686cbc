"""The Tonatiuh++ export read back: the scene parses as Open Inventor 2.1 ASCII (what a .tnhpp is)
into the tree Tonatiuh++ reads, and the OBJ mirror's vertices and normals are the grid's surface
points and normals (``DeviationGrid.points_and_normals``)."""

import math
import re

import numpy as np
import pytest

from troughscan.errors import InputError
from troughscan.io.tonatiuh import write_tonatiuh
from troughscan.optics import MirrorOptics, OpticalSetup, Receiver, Sun, buie_energy_csr
from troughscan.surface.grid import DeviationGrid

F = 1.71


# The optics stage's defaults (pillbox 4.65 mrad, 70 mm tube on the focal line, mirror 1/0/0, 1e6 rays, seed 0).
setup = OpticalSetup


# ---------------------------------------------------------------- a minimal Open Inventor reader
_TOKEN = re.compile(r'"[^"]*"|[{}\[\]]|[^\s{}\[\]"]+')


def tokens(text):
    """(token, line) pairs; '#' starts a comment to the end of the line (Inventor's rule)."""
    out = []
    for n, line in enumerate(text.splitlines()):
        line = line.split("#", 1)[0]
        out += [(t, n) for t in _TOKEN.findall(line)]
    return out


def parse_node(toks, i):
    """``[DEF name] Type { ... }`` at toks[i] → (node, next index). A body holds ``fields [ … ]``
    declarations, child nodes (in groups) and fields: a name then a node, or the values on its line."""
    name = None
    if toks[i][0] == "DEF":
        name, i = toks[i + 1][0], i + 2
    kind = toks[i][0]
    assert re.fullmatch(r"[A-Za-z_]\w*", kind), f"node type expected, got {kind!r} (line {toks[i][1]})"
    assert toks[i + 1][0] == "{", f"'{{' expected after {kind} (line {toks[i][1]})"
    node = {"type": kind, "def": name, "fields": {}, "children": [], "declared": []}
    i += 2
    while toks[i][0] != "}":
        tok, line = toks[i]
        if tok == "fields":
            assert toks[i + 1][0] == "["
            j = i + 2
            while toks[j][0] != "]":
                j += 1
            node["declared"] = [t for t, _ in toks[i + 2 : j]]
            i = j + 1
        elif tok == "DEF" or toks[i + 1][0] == "{":
            child, i = parse_node(toks, i)
            node["children"].append(child)
        elif toks[i + 1][1] != line:  # the field's value is a node on the next line
            node["fields"][tok], i = parse_node(toks, i + 1)
        else:
            j = i + 1
            while j < len(toks) and toks[j][1] == line and toks[j][0] != "}":
                j += 1
            node["fields"][tok] = [t for t, _ in toks[i + 1 : j]]
            i = j
    return node, i + 1


def read_scene(path):
    text = path.read_text()
    assert text.splitlines()[0] == "#Inventor V2.1 ascii"
    toks = tokens(text)
    root, end = parse_node(toks, 0)
    assert end == len(toks), "one root node, braces balanced"
    return root


def child(node, name):
    (found,) = [c for c in node["children"] if c["def"] == name]
    return found


def floats(values):
    return [float(v) for v in values]


def read_obj(path):
    V, VN, faces = [], [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if parts[0] == "v":
            V.append(floats(parts[1:]))
        elif parts[0] == "vn":
            VN.append(floats(parts[1:]))
        elif parts[0] == "f":
            refs = [tuple(int(k) for k in p.split("//")) for p in parts[1:]]
            assert len(refs) == 3, "Tonatiuh++ uses the first 3 vertices of a face: triangles only"
            faces.append(refs)
    return np.array(V), np.array(VN), np.array(faces)


def wavy_grid():
    k = 2 * np.pi / 1.5

    def fn(Y, Z):
        return 2e-3 * np.sin(k * Y) * np.cos(Z), 2e-3 * k * np.cos(k * Y) * np.cos(Z), -2e-3 * np.sin(k * Y) * np.sin(Z)

    return DeviationGrid.from_function(fn, focal_length=F, aperture=5.77, length=3.0, spacing=0.1, label="wavy")


# ---------------------------------------------------------------- tests
def test_scene_parses_as_open_inventor_into_the_tonatiuh_tree(tmp_path):
    grid = wavy_grid()
    system = setup(
        sun=Sun.gaussian(2.8e-3),
        receiver=Receiver(diameter=0.08, point=(1.72, 0.01, 0.0)),
        mirror=MirrorOptics(reflectivity=0.94, slope_error=2e-3, specularity_error=1e-3),
        incidence=0.2,
        tracking_error=0.01,
    )
    out = write_tonatiuh(tmp_path / "wavy.tnhpp", grid, system)
    scene = read_scene(out.scene)
    assert scene["type"] == "TSceneKit" and scene["fields"]["version"] == ['"2020"']
    sun = scene["fields"]["world"]["fields"]["sun"]
    assert scene["fields"]["world"]["type"] == "WorldKit" and sun["type"] == "SunKit"
    pos = sun["fields"]["position"]["fields"]
    g, a = math.radians(float(pos["azimuth"][0])), math.radians(float(pos["elevation"][0]))
    # the sun vector (cos θ cos τ, cos θ sin τ, sin θ) in the collector frame; Tonatiuh++'s (X, Y, Z) = (y, z, x)
    s = [math.cos(0.2) * math.cos(0.01), math.cos(0.2) * math.sin(0.01), math.sin(0.2)]
    assert np.allclose([math.sin(g) * math.cos(a), math.cos(g) * math.cos(a), math.sin(a)], [s[1], s[2], s[0]])
    shape = sun["fields"]["shape"]
    assert shape["type"] == "SunGaussian" and shape["declared"] == ["SFDouble", "sigma"]
    assert float(shape["fields"]["sigma"][0]) == pytest.approx(2.8e-3)
    root = scene["fields"]["group"]
    assert root["def"] == "Node" and root["type"] == "TSeparatorKit"
    trough = child(root["fields"]["group"], "troughscan")
    mirror = child(trough["fields"]["group"], "Mirror")
    kit = child(mirror["fields"]["group"], "Shape")
    assert kit["type"] == "TShapeKit" and kit["fields"]["shapeRT"]["type"] == "ShapeMesh"
    assert kit["fields"]["shapeRT"]["fields"]["file"] == [f'"{out.mesh.name}"'] and out.mesh.exists()
    material = kit["fields"]["materialRT"]
    assert material["type"] == "MaterialSpecular" and material["fields"]["distribution"] == ["Gaussian"]
    assert float(material["fields"]["reflectivity"][0]) == pytest.approx(0.94)
    # the specularity folded into the slope: sqrt(2² + (1/2)²) mrad
    assert float(material["fields"]["slope"][0]) == pytest.approx(math.hypot(2e-3, 0.5e-3), rel=1e-9)
    receiver = child(trough["fields"]["group"], "Receiver")
    tr = receiver["fields"]["transform"]["fields"]
    assert np.allclose(floats(tr["translation"]), [0.01, 0.0, 1.72])  # (y_r, z_mid, x_r)
    assert floats(tr["rotation"]) == [1, 0, 0, 90] and np.allclose(floats(tr["scale"]), [0.04, 0.04, 1])
    tube = child(receiver["fields"]["group"], "Shape")
    assert tube["fields"]["shapeRT"]["type"] == "ShapeCylinder"
    assert tube["fields"]["profileRT"]["fields"] == {"uSize": ["360d"], "vSize": ["3"]}
    assert tube["fields"]["materialRT"]["type"] == "MaterialAbsorber"
    script = out.script.read_text()
    assert f'tn.fileOpen("{out.scene.name}")' in script
    assert 'tn.FindInterception("//Node/troughscan/Receiver/Shape", rays)' in script


@pytest.mark.parametrize(
    ("sun", "node", "field", "value"),
    [(Sun.pillbox(4.3e-3), "SunShapePillbox", "thetaMax", 4.3e-3), (Sun.buie(0.1), "SunBuie", "csr", None)],
)
def test_pillbox_and_buie_suns(tmp_path, sun, node, field, value):
    system = setup(sun=sun)
    out = write_tonatiuh(tmp_path / "s.tnhpp", wavy_grid(), system)
    shape = read_scene(out.scene)["fields"]["world"]["fields"]["sun"]["fields"]["shape"]
    assert shape["type"] == node
    expected = value if value is not None else buie_energy_csr(0.1)  # Tonatiuh++ takes the energy share
    assert float(shape["fields"][field][0]) == pytest.approx(expected, rel=1e-9)


def test_obj_vertices_and_normals_are_the_grid_surface(tmp_path):
    grid = wavy_grid()
    out = write_tonatiuh(tmp_path / "m.tnhpp", grid, setup())
    V, VN, faces = read_obj(out.mesh)
    S, N = grid.points_and_normals()
    ny, nz = grid.y.size, grid.z.size
    assert V.shape == VN.shape == (ny * nz, 3) and out.vertices == ny * nz
    assert faces.shape == (2 * (ny - 1) * (nz - 1), 3, 2) and out.triangles == len(faces)
    assert (faces[..., 0] == faces[..., 1]).all(), "each vertex carries its own normal"
    # back to the collector frame: (x, y, z) = (Z, X, Y); 10 significant digits of ≤ 6 m
    assert np.abs(V[:, [2, 0, 1]] - S.reshape(-1, 3)).max() < 5e-9
    assert np.abs(VN[:, [2, 0, 1]] - N.reshape(-1, 3)).max() < 1e-9
    tri = V[faces[..., 0] - 1]
    geometric = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # counter-clockwise seen from the focus: the facet normal agrees with its vertices' normals
    assert (np.einsum("ij,ikj->ik", geometric, VN[faces[..., 1] - 1]) > 0).all()
    # the triangles tile the aperture once: projected area = width × length
    area = 0.5 * np.abs(geometric[:, 2]).sum()
    assert area == pytest.approx((grid.y[-1] - grid.y[0]) * (grid.z[-1] - grid.z[0]), rel=1e-9)


def test_bad_input_and_atomic_outputs(tmp_path):
    grid = wavy_grid()
    with pytest.raises(InputError, match="tnhpp"):
        write_tonatiuh(tmp_path / "x.json", grid, setup())
    with pytest.raises(InputError, match="DeviationGrid"):
        write_tonatiuh(tmp_path / "x.tnhpp", "grid.npz", setup())
    with pytest.raises(InputError, match="setup"):
        write_tonatiuh(tmp_path / "x.tnhpp", grid, "pillbox")
    mesh = tmp_path / "x.obj"
    mesh.write_text("an input\n")
    with pytest.raises(InputError, match="input"):
        write_tonatiuh(tmp_path / "x.tnhpp", grid, setup(), inputs=[mesh])
    assert mesh.read_text() == "an input\n" and not (tmp_path / "x.tnhpp").exists()
    write_tonatiuh(tmp_path / "x.tnhpp", grid, setup())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.obj", "x.tnhpp", "x.tnhpps"]
