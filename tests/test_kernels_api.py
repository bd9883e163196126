"""The public surface of ``ifg_warp.kernels``: every kernel module launches its (private) kernels through public
``launch_*`` functions, nothing outside ``kernels/`` reaches a private name of a kernel module, and one
``@wp.func`` holds the signed mesh query."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
import warp as wp

from ifg_warp.kernels.sdf import sdf_query, signed_distance
from ifg_warp.runtime import aot

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("ifg_warp", "benchmarks", "tests", "examples", "scripts")
KERNEL_PACKAGES = ("ifg_warp.kernels", "kernels")  # installed name, and the source folder seen from the repo root
PRIVATE_KERNEL_ATTR = re.compile(r"^_\w*kernel$")


def _is_kernel_module(name: str | None) -> bool:
    return name is not None and any(name == p or name.startswith(p + ".") for p in KERNEL_PACKAGES)


def _absolute(node: ast.ImportFrom, package: str | None) -> str | None:
    """The absolute module name of a ``from ... import`` (relative ones resolved against ``package``)."""
    if node.level == 0:
        return node.module
    if not package:
        return None
    base = package.split(".")
    if node.level > 1:
        base = base[: -(node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def private_kernel_uses(source: str, package: str | None = None) -> list[str]:
    """Private names of kernel modules that ``source`` reaches, as ``"line: what"`` strings.

    Caught: ``from <kernel module> import _x``; ``alias._x`` and ``getattr(alias, "_x")`` where ``alias`` is bound
    to a kernel module (``from ifg_warp.kernels import sdf as alias``, ``import ifg_warp.kernels.sdf as alias``, or
    the dotted path itself); any attribute named like a private kernel (``._name_kernel``). ``package`` is the
    dotted package of the file, to resolve relative imports (``from ..kernels import sdf``).
    """
    tree = ast.parse(source)
    aliases: set[str] = set()  # names bound to kernel modules (or to the kernel package)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = _absolute(node, package)
            if _is_kernel_module(mod):
                for a in node.names:
                    if a.name.startswith("_"):
                        found.append(f"{node.lineno}: from {mod} import {a.name}")
                    elif mod in KERNEL_PACKAGES:  # a submodule of the package
                        aliases.add(a.asname or a.name)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if _is_kernel_module(a.name):
                    if any(part.startswith("_") for part in a.name.split(".")):
                        found.append(f"{node.lineno}: import {a.name}")
                    if a.asname:
                        aliases.add(a.asname)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_"):
            base = node.value
            dotted = ast.unparse(base)
            if (isinstance(base, ast.Name) and base.id in aliases) or _is_kernel_module(dotted):
                found.append(f"{node.lineno}: {dotted}.{node.attr}")
            elif PRIVATE_KERNEL_ATTR.match(node.attr):
                found.append(f"{node.lineno}: .{node.attr}")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "getattr"
              and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str)
              and node.args[1].value.startswith("_")):
            base = node.args[0]
            if (isinstance(base, ast.Name) and base.id in aliases) or _is_kernel_module(ast.unparse(base)):
                found.append(f"{node.lineno}: getattr({ast.unparse(base)}, {node.args[1].value!r})")
    return sorted(set(found))


def _package_of(path: Path) -> str | None:
    rel = path.relative_to(ROOT)
    if rel.parts[0] != "ifg_warp":
        return None
    return ".".join(rel.parts[:-1])


def test_nothing_outside_kernels_reaches_a_private_kernel_name():
    files = [p for d in SCANNED for p in sorted((ROOT / d).rglob("*.py"))]
    assert len(files) > 50  # the scan saw the package, its tests and scripts
    bad = {}
    for p in files:
        uses = private_kernel_uses(p.read_text(), _package_of(p))
        if uses:
            bad[str(p.relative_to(ROOT))] = uses
    assert bad == {}


@pytest.mark.parametrize("source, package", [
    ("from ifg_warp.kernels import sdf\nsdf._mesh_sdf_kernel", None),
    ("from ifg_warp.kernels import sdf as k\nk._image_dim(1, 2)", None),
    ("from ..kernels import votes as kv\nwp.launch(kv._vote_kernel, dim=1)", "ifg_warp.regions"),
    ("from ...kernels import votes as kv\nkv._cols", "ifg_warp.regions.segmenters"),
    ("from ifg_warp.kernels.sdf import _mesh_sdf_kernel", None),
    ("from ..kernels.common import _private", "ifg_warp.synthesis"),
    ("import ifg_warp.kernels.sdf as k\nk._mesh_sdf_kernel", None),
    ("import ifg_warp.kernels.sdf\nifg_warp.kernels.sdf._mesh_sdf_kernel", None),
    ("from ifg_warp.kernels import sdf\ngetattr(sdf, '_mesh_sdf_kernel')", None),
    ("handle = energy_module._contacts_kernel", None),  # whatever the module was bound to
])
def test_checker_catches_private_uses(source, package):
    assert private_kernel_uses(source, package)


def test_checker_passes_public_uses():
    src = ("from ifg_warp.kernels import sdf as ksdf, votes\nfrom ..kernels.common import ObjectBatch\n"
           "ksdf.launch_mesh_sdf(1, p, 1.0, False, d, c, n, g, f)\nvotes.launch_vote\nself._scene_objects\n"
           "x._private_but_not_a_kernel_module\ngetattr(obj, '_cache')\n")
    assert private_kernel_uses(src, "ifg_warp.objects") == []


def _kernel_modules():
    return [importlib.import_module(n) for n in aot.kernel_module_names()]


def test_kernels_are_private_and_launched_by_public_functions():
    """Every kernel is ``_<operation>_kernel``, launched from a public ``launch_*`` function of its own module (no
    dead kernels); modules with kernels export documented launchers."""
    from warp._src.context import Kernel

    mods = _kernel_modules()
    assert {m.__name__.rsplit(".", 1)[1] for m in mods} >= {"kinematics", "sdf", "contacts", "penetration", "votes"}
    for mod in mods:
        kernels = {n for n, v in vars(mod).items() if isinstance(v, Kernel) and v.func.__module__ == mod.__name__}
        launchers = {n: v for n, v in vars(mod).items()
                     if callable(v) and n.startswith("launch_") and getattr(v, "__module__", None) == mod.__name__}
        bad_names = sorted(n for n in kernels if not PRIVATE_KERNEL_ATTR.match(n))
        assert bad_names == [], f"{mod.__name__}: public kernels {bad_names}"
        assert not kernels or launchers, f"{mod.__name__} has kernels but no launch_* function"
        for n, fn in launchers.items():
            assert fn.__doc__ and len(fn.__doc__.strip()) > 20, f"{mod.__name__}.{n} has no docstring"
        # which kernels do the public launchers (or the private helpers they call) name?
        tree = ast.parse(Path(mod.__file__).read_text())
        funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
        named = set()
        todo, seen = [n for n in funcs if n.startswith("launch_")], set()
        while todo:
            f = todo.pop()
            if f in seen:
                continue
            seen.add(f)
            names = {x.id for x in ast.walk(funcs[f]) if isinstance(x, ast.Name)}
            named |= names & kernels
            todo += [n for n in names if n in funcs and not n.startswith("launch_") and n not in kernels]
        assert kernels - named == set(), f"{mod.__name__}: kernels no launcher runs: {sorted(kernels - named)}"


def _calls_of(tree: ast.Module, attr: str) -> set[str]:
    """Top-level functions of ``tree`` that call ``wp.<attr>``."""
    out = set()
    for fn in tree.body:
        if isinstance(fn, ast.FunctionDef):
            for x in ast.walk(fn):
                if isinstance(x, ast.Call) and isinstance(x.func, ast.Attribute) and x.func.attr == attr:
                    out.add(fn.name)
    return out


def test_one_signed_mesh_query():
    """Only ``sdf.mesh_query_signed`` runs the signed BVH point queries (plus ``sdf_query``'s local winding-number
    check of edge/vertex ties): every other kernel reaches the object's signed distance through it."""
    where = {"mesh_query_point_sign_normal": set(), "mesh_query_point_sign_winding_number": set(),
             "mesh_query_point": set(), "mesh_query_point_no_sign": set()}
    for p in sorted((ROOT / "kernels").glob("*.py")):
        tree = ast.parse(p.read_text())
        for attr, s in where.items():
            s |= {f"{p.stem}.{f}" for f in _calls_of(tree, attr)}
    assert where == {
        "mesh_query_point_sign_normal": {"sdf.mesh_query_signed"},
        "mesh_query_point_sign_winding_number": {"sdf.mesh_query_signed", "sdf.sdf_query"},
        "mesh_query_point": set(),
        "mesh_query_point_no_sign": {"sdf.mesh_query_signed", "contacts._contacts_kernel"},  # shells; region sub-mesh
    }


@wp.kernel
def _signed_queries_probe(mesh: wp.uint64, winding: int, points: wp.array(dtype=wp.vec3), max_dist: float,
                          out: wp.array2d(dtype=float)):
    i = wp.tid()
    q = signed_distance(mesh, winding, 0.0, points[i], max_dist)
    d, c, n, g, f = sdf_query(mesh, points[i], max_dist, winding, 0.0)
    out[i, 0] = q.d
    out[i, 1] = d
    out[i, 2] = float(q.hit)
    out[i, 3] = float(q.face)
    out[i, 4] = float(f)


@pytest.mark.parametrize("winding", [0, 1])
def test_energy_and_exact_sdf_share_the_query(winding):
    """The energy's ``signed_distance`` and the exact ``sdf_query`` run one query: on a convex mesh (no sign ties)
    the same signed distance and closest face inside and outside, in both sign modes; both miss beyond the radius."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    mesh = wp.Mesh(points=wp.array(np.asarray(m.vertices, np.float32), dtype=wp.vec3, device="cpu"),
                   indices=wp.array(np.asarray(m.faces, np.int32).reshape(-1), dtype=wp.int32, device="cpu"),
                   support_winding_number=True)
    rng = np.random.default_rng(4)
    u = rng.normal(size=(200, 3))
    r = np.where(rng.random(200) < 0.5, rng.uniform(0.01, 0.045, 200), rng.uniform(0.055, 0.09, 200))  # [m] off the
    pts = u / np.linalg.norm(u, axis=1, keepdims=True) * r[:, None]  # facets' band (inscribed: faces 0.5 mm inside)
    pts[-1] = (0.5, 0.0, 0.0)  # 0.45 m from the surface: beyond the radius
    out = wp.zeros((len(pts), 5), dtype=float, device="cpu")
    wp.launch(_signed_queries_probe, dim=len(pts), device="cpu",
              inputs=[mesh.id, winding, wp.array(pts.astype(np.float32), dtype=wp.vec3, device="cpu"), 0.2], outputs=[out])
    o = out.numpy()
    hit = o[:, 2] == 1
    assert hit[:-1].all() and not hit[-1]
    np.testing.assert_array_equal(o[hit, 0], o[hit, 1])  # signed distance [m], bit for bit
    np.testing.assert_array_equal(o[hit, 3], o[hit, 4])  # closest face
    r = np.linalg.norm(pts[:-1], axis=1)
    assert np.all(np.sign(o[:-1, 0]) == np.sign(r - 0.05))  # negative inside, positive outside
    assert (o[:-1, 0] < 0).sum() > 20 and (o[:-1, 0] > 0).sum() > 20
    np.testing.assert_allclose(o[:-1, 0], r - 0.05, atol=2.5e-3)  # the icosphere's facets are within 2.5 mm
    assert o[-1, 0] == o[-1, 1] == np.float32(0.2) and o[-1, 4] == -1
