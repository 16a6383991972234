"""The package graph: acyclic, every import of a package declared in its package.xml, each package importable alone.

xt28_msgs_py is the ground floor (it depends on no other package of the stack), xt28_sim builds on it,
xt28_waypoints on both, xt28_policy on all three.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import xml.etree.ElementTree as ET
from graphlib import TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("xt28_msgs_py", "xt28_sim", "xt28_waypoints", "xt28_policy")


def declared(package: str) -> set[str]:
    """The stack's packages that ``package``'s package.xml declares as dependencies."""
    root = ET.parse(ROOT / package / "package.xml").getroot()
    deps = {e.text.strip() for tag in ("depend", "exec_depend", "build_depend") for e in root.iter(tag)}
    return deps & set(PACKAGES)


def modules(package: str) -> list[Path]:
    return sorted((ROOT / package / package).rglob("*.py"))


def imported(package: str) -> dict[str, set[str]]:
    """Per stack package: the modules of ``package`` that import it (at any depth of the code)."""
    found: dict[str, set[str]] = {}
    for path in modules(package):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
                     else [])
            for name in names:
                top = name.split(".")[0]
                if top in PACKAGES and top != package:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def test_the_graph_is_acyclic_with_msgs_at_the_bottom():
    graph = {p: declared(p) for p in PACKAGES}
    order = list(TopologicalSorter(graph).static_order())  # raises CycleError on a cycle
    assert order == list(PACKAGES)
    assert graph["xt28_msgs_py"] == set()


@pytest.mark.parametrize("package", PACKAGES)
def test_every_import_is_declared(package):
    undeclared = {dep: sorted(files) for dep, files in imported(package).items() if dep not in declared(package)}
    assert not undeclared, f"{package} imports packages its package.xml does not declare: {undeclared}"


_ALONE = """
import importlib, importlib.abc, pkgutil, sys
allowed = set(sys.argv[2].split(",")) if sys.argv[2] else set()
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top.startswith("xt28_") and top != sys.argv[1] and top not in allowed:
            raise ImportError(f"{sys.argv[1]} imported {name}, which it does not declare")
        return None
sys.meta_path.insert(0, Block())
pkg = importlib.import_module(sys.argv[1])
for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
    importlib.import_module(info.name)
print("ok")
"""


@pytest.mark.parametrize("package", PACKAGES)
def test_each_package_imports_with_only_its_declared_dependencies(package):
    """Every module of the package imports in a process where the undeclared stack packages are missing."""
    out = subprocess.run([sys.executable, "-c", _ALONE, package, ",".join(sorted(declared(package)))],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-3000:]
