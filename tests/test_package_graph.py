"""The package graph: acyclic, every import of a package declared in its package.xml and every declaration used,
each package importable alone.

xt28_msgs_py is the ground floor (it depends on no other package of the stack), xt28_sim builds on it,
xt28_waypoints on both, xt28_policy on all three.  Beyond the stack, every module a package imports is declared
in its package.xml: a ROS package by its name, anything else by its rosdep-style key (``python3-<name>``, with
``-pip`` where it comes from PyPI only), and pinned in requirements.txt, from which the set-up installs it.
(``setup.py`` keeps ``install_requires=["setuptools"]``, as ROS 2's ament_python packages do: pip installs the
pinned set, and colcon does not resolve dependencies.)
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from graphlib import TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("xt28_msgs_py", "xt28_sim", "xt28_waypoints", "xt28_policy")


#: the ROS packages the stack imports, declared by their names (the set-up installs them from ros-jazzy-* wheels)
ROS_PACKAGES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "std_msgs", "sensor_msgs", "nav_msgs",
                "geometry_msgs", "rosgraph_msgs", "diagnostic_msgs", "std_srvs"}
#: every other module the packages import: (its key in package.xml, the distribution pinned in requirements.txt)
THIRD_PARTY = {
    "numpy": ("python3-numpy", "numpy"),
    "scipy": ("python3-scipy", "scipy"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "psutil": ("python3-psutil", "psutil"),
    "yaml": ("python3-yaml", "PyYAML"),
    "pybullet": ("python3-pybullet-pip", "pybullet"),
    "gymnasium": ("python3-gymnasium-pip", "gymnasium"),
    "laspy": ("python3-laspy-pip", "laspy"),
    "open3d": ("python3-open3d-pip", "open3d"),
    "CSF": ("python3-cloth-simulation-filter-pip", "cloth-simulation-filter"),
    "threadpoolctl": ("python3-threadpoolctl-pip", "threadpoolctl"),
    "torch": ("python3-torch-pip", "torch"),
    "stable_baselines3": ("python3-stable-baselines3-pip", "stable_baselines3"),
    "ray": ("python3-ray-pip", "ray"),
    "mcap": ("python3-mcap-pip", "mcap"),
    "mcap_ros2": ("python3-mcap-ros2-support-pip", "mcap-ros2-support"),
}
#: what a package needs at run time but never imports by name: (package, its key in package.xml, the pinned dist.)
RUNTIME_ONLY = (
    ("xt28_sim", "python3-lazrs-pip", "lazrs"),  # laspy's LAZ backend
)


def all_declared(package: str) -> set[str]:
    """Every dependency ``package``'s package.xml declares (build, exec or both)."""
    root = ET.parse(ROOT / package / "package.xml").getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend", "build_depend") for e in root.iter(tag)}


def declared(package: str) -> set[str]:
    """The stack's packages that ``package``'s package.xml declares as dependencies."""
    return all_declared(package) & set(PACKAGES)


def modules(package: str) -> list[Path]:
    return sorted((ROOT / package / package).rglob("*.py"))


def imported(package: str, stack: bool = True) -> dict[str, set[str]]:
    """Per imported top-level module: the modules of ``package`` that import it (at any depth of the code); the
    stack's other packages (``stack``), or every module outside the standard library and the stack."""
    found: dict[str, set[str]] = {}
    for path in modules(package):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
                     else [])
            for name in names:
                top = name.split(".")[0]
                wanted = (top in PACKAGES and top != package) if stack else \
                    (top not in PACKAGES and top not in sys.stdlib_module_names and top != "__future__")
                if wanted:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def pinned() -> set[str]:
    """The distributions requirements.txt pins (normalised: lower case, ``-`` for ``_``)."""
    names = (re.split(r"[=<>~!\[; ]", line.strip())[0] for line in (ROOT / "requirements.txt").read_text().splitlines())
    return {n.lower().replace("_", "-") for n in names if n and not n.startswith("#")}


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


@pytest.mark.parametrize("package", PACKAGES)
def test_every_third_party_import_is_declared_and_pinned(package):
    """What a package imports beyond the stack is in its package.xml, and pip's distribution of it is pinned."""
    declared_here, pins = all_declared(package), pinned()
    problems = []
    for module, files in sorted(imported(package, stack=False).items()):
        if module in ROS_PACKAGES:
            key, dist = module, "ros-jazzy-rclpy"  # (rclpy's wheels and common_interfaces' bring the messages)
        elif module in THIRD_PARTY:
            key, dist = THIRD_PARTY[module]
        else:
            problems.append(f"{module} (in {sorted(files)[0]}): unknown here; add it to THIRD_PARTY")
            continue
        if key not in declared_here:
            problems.append(f"{module} (in {sorted(files)[0]}): {package}/package.xml lacks <exec_depend>{key}")
        if dist.lower().replace("_", "-") not in pins:
            problems.append(f"{module}: requirements.txt does not pin {dist}")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_declared_dependency_is_used(package):
    """The other way round: each dependency in the package.xml is imported by the package, or is a ROS message
    package whose types it names in a string of the code (a recorder subscribes to
    "diagnostic_msgs/msg/DiagnosticArray"; not in a comment or docstring), or is listed in RUNTIME_ONLY: no stale
    declarations."""
    literals = {node.value for path in modules(package) for node in ast.walk(ast.parse(path.read_text()))
                if isinstance(node, ast.Constant) and isinstance(node.value, str)}
    by_name = {text.split("/")[0] for text in literals if re.fullmatch(r"\w+/(msg/|srv/)?[A-Z]\w*", text)}
    used = set(imported(package)) | {module if module in ROS_PACKAGES else THIRD_PARTY[module][0]
                                     for module in imported(package, stack=False)
                                     if module in ROS_PACKAGES or module in THIRD_PARTY}
    used |= {key for pkg, key, _ in RUNTIME_ONLY if pkg == package}
    stale = sorted(all_declared(package) - used - by_name)
    assert not stale, f"{package}/package.xml declares what it does not use: {stale}"


@pytest.mark.parametrize(("package", "key", "dist"), RUNTIME_ONLY)
def test_runtime_only_dependencies_are_declared_and_pinned(package, key, dist):
    assert key in all_declared(package), f"{package}/package.xml lacks <exec_depend>{key}"
    assert dist in pinned(), f"requirements.txt does not pin {dist}"


#: names that the ground floor and a package above it both define at module level, each for its own thing: a
#: command's ``main``, a package's ``require`` (raising its own errors) and ``__all__``; ``roll_pitch_yaw`` of a
#: quaternion in a recording (xt28_msgs_py.run_log) and of a rotation matrix in the simulator's sensors
OWN_NAMES = {"main", "require", "__all__", "roll_pitch_yaw"}


def _bound(target: ast.expr) -> list[str]:
    """The names an assignment's target binds: a name, or those a tuple or list unpacks into."""
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, (ast.Tuple, ast.List)):
        return [name for element in target.elts for name in _bound(element)]
    if isinstance(target, ast.Starred):
        return _bound(target.value)
    return []  # (an attribute or an item: nothing new bound)


def module_level_names(package: str) -> dict[str, list[str]]:
    """Per name: the modules of ``package`` that define it at module level (a function, class or assignment)."""
    found: dict[str, list[str]] = {}
    for path in modules(package):
        for node in ast.parse(path.read_text(), str(path)).body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names = [node.name]
            elif isinstance(node, ast.Assign):
                names = [name for target in node.targets for name in _bound(target)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names = [node.target.id]
            else:
                names = []
            for name in names:
                found.setdefault(name, []).append(str(path.relative_to(ROOT)))
    return found


def test_the_ground_floors_facts_have_no_second_home_above_it():
    """What xt28_msgs_py defines (the observation layout, the piston conversion, rates, joint order, command
    codes, topic names, ...) is only imported (or re-exported) above it, never defined again."""
    floor = module_level_names("xt28_msgs_py")
    for name in ("OBS_SIZE", "FIELDS", "assemble", "scale_heightmap", "piston_action", "piston_length",
                 "PISTON_STROKE_M", "ARTICULATION_LIMIT_RAD", "TARGET_DISTANCE_DEFAULT_M", "CONTROL_PERIOD_NS"):
        assert name in floor, f"{name} is not defined on the ground floor"
    again = {p: {n: where for n, where in module_level_names(p).items() if n in floor and n not in OWN_NAMES}
             for p in PACKAGES[1:]}
    assert not any(again.values()), f"defined again above xt28_msgs_py: {again}"
