"""The package's shape: stage packages over the hand / object layers over the kernels, no import cycles, no private
names reached across modules, no oversized modules, every subpackage installed, and the product speaks of itself."""

from __future__ import annotations

import ast
import re
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 520  # "no module over ~500 lines"

# Layers, lowest first: a module may import from its own layer or below, never above.
LAYERS = [
    {"kernels"},
    {"runtime"},
    {"enums", "config_io"},
    {"hand", "objects"},
    {"rendering"},
    {"regions", "synthesis", "sim", "formats"},
    {"reference", "viz", "scenes"},
    {"pipeline"},
    {"dataset"},
    {"sampler"},
    {"bench", "cli", "commands", "viewer"},
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _modules() -> dict[str, Path]:
    """Dotted module name -> source file, for ifg_warp and its kernels (installed as ifg_warp.kernels)."""
    out = {}
    for base, pkg in ((ROOT / "ifg_warp", "ifg_warp"), (ROOT / "kernels", "ifg_warp.kernels")):
        for f in sorted(base.rglob("*.py")):
            parts = list(f.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([pkg, *parts])] = f
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _imports(name: str) -> list[tuple[str, list[str], int]]:
    """(imported module, names taken from it, line) for every import in module ``name`` (function-level too)."""
    tree = ast.parse(MODULES[name].read_text())
    pkg = name if _is_package(name) else name.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.append((mod, [a.name for a in node.names], node.lineno))
    return found


def _resolve(mod: str, names: list[str]) -> list[str]:
    """The ifg_warp modules an import statement loads (``from pkg import submodule`` loads the submodule)."""
    out = []
    if mod in MODULES:
        out.append(mod)
    out += [f"{mod}.{n}" for n in names if f"{mod}.{n}" in MODULES]
    return out


def _layer(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def _graph() -> dict[str, set[str]]:
    g = {}
    for name in MODULES:
        deps = set()
        for mod, names, _ in _imports(name):
            if mod.startswith("ifg_warp"):
                deps.update(d for d in _resolve(mod, names) if d != name)
        g[name] = deps
    return g


def test_no_module_is_oversized():
    big = {n: len(f.read_text().splitlines()) for n, f in MODULES.items()}
    big = {n: k for n, k in big.items() if k > MAX_LINES}
    assert not big, f"modules over {MAX_LINES} lines: {big}"


def test_imports_only_go_down_the_layers():
    assert set(RANK) >= {_layer(n) for n in MODULES if _layer(n)}, "a top-level module or package has no layer"
    bad = []
    for name in MODULES:
        here = _layer(name)
        if not here:
            continue
        for mod, names, line in _imports(name):
            for dep in _resolve(mod, names) if mod.startswith("ifg_warp") else []:
                there = _layer(dep)
                if there and there != here and RANK[there] > RANK[here]:
                    bad.append(f"{name}:{line} imports {dep} (layer {there!r} is above {here!r})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles_between_modules():
    g = _graph()
    # a package's __init__ re-exporting its submodules is not a cycle of the code: leave those edges out
    g = {n: {d for d in deps if not (_is_package(n) and d.startswith(n + "."))} for n, deps in g.items()}
    g = {n: {d for d in deps if not (_is_package(d) and n.startswith(d + "."))} for n, deps in g.items()}
    state, stack, cycles = {}, [], []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(g[n]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(g):
        if n not in state:
            visit(n)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_private_names_reached_across_modules():
    bad = []
    for name, path in MODULES.items():
        for mod, names, line in _imports(name):
            if mod.startswith("ifg_warp") and mod != name:
                bad += [f"{name}:{line} imports {mod}.{n}" for n in names if n.startswith("_") and not n.startswith("__")]
        tree = ast.parse(path.read_text())
        aliases = {}  # local name -> ifg_warp module it stands for
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("ifg_warp"):
                        aliases[a.asname or a.name.split(".")[0]] = a.name if a.asname else "ifg_warp"
            elif isinstance(node, ast.ImportFrom):
                for mod in _resolve(*(_imports_one(name, node))):
                    if mod != name and (mod.rsplit(".", 1)[-1] in [a.name for a in node.names]):
                        a = next(a for a in node.names if a.name == mod.rsplit(".", 1)[-1])
                        aliases[a.asname or a.name] = mod
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                bad.append(f"{name}:{node.lineno} uses {aliases[node.value.id]}.{node.attr}")
    assert not bad, "\n".join(bad)


def _imports_one(name: str, node: ast.ImportFrom) -> tuple[str, list[str]]:
    pkg = name if _is_package(name) else name.rsplit(".", 1)[0]
    if node.level:
        base = pkg.split(".")
        base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else [])), [a.name for a in node.names]
    return node.module or "", [a.name for a in node.names]


def test_every_subpackage_is_installed():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    on_disk = {n for n in MODULES if _is_package(n)} | {"ifg_warp.assets", "ifg_warp.assets.leap_hand"}
    assert listed == on_disk, f"missing from pyproject: {sorted(on_disk - listed)}; not on disk: {sorted(listed - on_disk)}"


def _tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an unpacked source tree): walk it
        skip = {".git", ".venv", ".cache", "build", "dist", "outputs", "__pycache__", ".pytest_cache"}
        out = "\n".join(str(p.relative_to(ROOT)) for p in sorted(ROOT.rglob("*"))
                        if p.is_file() and not skip & set(p.relative_to(ROOT).parts))
    files = []
    for rel in out.split():
        p = ROOT / rel
        if p.suffix in {".png", ".npz", ".jpg", ".glb"} or not p.is_file():
            continue
        files.append(p)
    return files


WORKPLACE_WORDS = re.compile(r"\bsessions?\b|\bsubagents?\b|\bhelper agents?\b", re.IGNORECASE)


def test_the_product_speaks_of_itself_only():
    me = Path(__file__).resolve()
    hits = []
    for p in _tracked_text_files():
        if p.resolve() == me:
            continue
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if WORKPLACE_WORDS.search(line) or WORKPLACE_WORDS.search(p.name):
                hits.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()[:100]}")
    assert not hits, f"{len(hits)} lines speak of how the work was organised:\n" + "\n".join(hits[:40])
