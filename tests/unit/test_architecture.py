"""The package layout holds: every import statement in src/ (at module level or inside a
function, absolute or relative) goes to the module's own layer or a lower one, no modules
import each other in a circle, only the ROS adapters and the apps import ROS, and no module
is longer than `MAX_LINES`.

Layers, low to high:
  0 ROS-free names: jelly_sim_node.params, the jelly_sim_node package, jelly_msgs_py.topics
  1 jelly_sim_node.physics        2 jelly_sim_node.flow
  3 the simulation loop: jelly_sim_node.simulation and any other top-level jelly_sim_node module
  4 the analysis library: jelly_analysis_node (but .ros)
  5 jelly_sim_node.io (writes the run-file layout the analysis defines and reads) and
    jelly_sim_node.twin (the twin library: fit, assimilation, forecasts)
  6 ROS adapters: jelly_msgs_py, jelly_sim_node.ros, jelly_analysis_node.ros
  7 apps: jelly_sim_node.apps
Across packages: jelly_msgs_py imports neither of the others, and jelly_analysis_node does
not import jelly_sim_node (the analysis of tracked animals needs no simulator; the ROS
packages' dependencies have no cycle).
Only import statements count: the names a package hands to ``lazy_loader.attach`` (its
public API, imported on first use) are not imports."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

MAX_LINES = 600
PACKAGES = ("jelly_sim_node", "jelly_analysis_node", "jelly_msgs_py")
ROS_LAYER, APPS_LAYER = 6, 7
LAYER_NAMES = {0: "ROS-free names", 1: "physics", 2: "flow", 3: "simulation loop",
               4: "analysis library", 5: "io and twin library", 6: "ROS adapters", 7: "apps"}
# ROS 2 client libraries and message packages (message packages by their name's ending).
ROS_PACKAGES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "rosidl_runtime_py",
                "rosidl_parser", "ament_index_python", "launch", "launch_ros",
                "message_filters", "rosbag2_py", "tf2_ros", "rpyutils"}
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces", "_actions")


def layer(module: str) -> int:
    """The layer of one of our modules (a package stands for its ``__init__``)."""
    parts = module.split(".")
    top, sub = parts[0], parts[1] if len(parts) > 1 else None
    if top == "jelly_sim_node":
        if sub in (None, "params"):
            return 0
        return {"physics": 1, "flow": 2, "io": 5, "twin": 5, "ros": 6, "apps": 7}.get(sub, 3)
    if top == "jelly_analysis_node":
        return 6 if sub == "ros" else 4
    if top == "jelly_msgs_py":
        return 0 if sub == "topics" else 6
    raise ValueError(f"{module}: no layer for this package")


def is_ros(module: str) -> bool:
    top = module.split(".")[0]
    return top in ROS_PACKAGES or top.endswith(ROS_SUFFIXES)


@dataclass(frozen=True)
class Import:
    source: str  # the importing module
    target: str  # the imported module (ours: the deepest module the statement names)
    path: Path
    line: int

    def where(self) -> str:
        return f"{self.path}:{self.line}"


def find_modules(src: Path) -> dict[str, Path]:
    """Every module of `PACKAGES` under ``src`` (``src/<distribution>/<package>/...``)."""
    modules = {}
    for package in PACKAGES:
        root = src / package / package
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def resolve(name: str, modules: dict[str, Path]) -> str:
    """Ours: the longest prefix of ``name`` that is one of our modules; other packages: as
    named."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in modules:
            return ".".join(parts[:k])
    return name


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> list[Import]:
    """Every import statement of one module, wherever it stands in the file."""
    is_package = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package, up level - 1 more
                package = module.split(".") if is_package else module.split(".")[:-1]
                base = package[: len(package) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module
            # `from p import name`: name is a submodule of p or a name defined in p.
            names = [f"{prefix}.{alias.name}" if f"{prefix}.{alias.name}" in modules
                     else prefix for alias in node.names]
        out += [Import(module, resolve(name, modules), modules[module], node.lineno)
                for name in names]
    return out


@dataclass
class Tree:
    """Our modules (name -> file, shown relative to src/'s parent) and their imports."""

    modules: dict[str, Path]
    imports: list[Import]

    def __repr__(self) -> str:  # pytest shows the fixture beside a failure
        return f"<{len(self.modules)} modules, {len(self.imports)} imports>"


def import_graph(src: Path) -> Tree:
    modules = {name: path.relative_to(src.parent) for name, path in find_modules(src).items()}
    imports = [i for module, path in modules.items()
               for i in imports_of(module, src.parent / path, modules)
               if i.target != i.source]
    return Tree(modules, sorted(imports, key=lambda i: (str(i.path), i.line, i.target)))


def cycles(modules: dict[str, Path], imports: list[Import]) -> list[list[Import]]:
    """One shortest circle of imports through each group of modules that import each other
    (the strongly connected components of the import graph, Tarjan's algorithm)."""
    edges: dict[str, dict[str, Import]] = {m: {} for m in modules}
    for i in imports:
        if i.target in modules:
            edges[i.source].setdefault(i.target, i)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges[v]:
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while (w := stack.pop()) != v:
                group.append(w)
            groups.append([v, *group])

    for v in sorted(modules):
        if v not in index:
            connect(v)
    found = []
    for group in groups:
        if len(group) < 2:
            continue
        start, members = min(group), set(group)
        # Breadth first from `start` back to it, inside the group: a shortest circle.
        came: dict[str, Import] = {}
        frontier = [start]
        while frontier and start not in came:
            nxt = []
            for v in frontier:
                for w, imp in sorted(edges[v].items()):
                    if w in members and w not in came:
                        came[w] = imp
                        nxt.append(w)
            frontier = nxt
        circle, v = [], start
        while True:
            circle.append(came[v])
            v = came[v].source
            if v == start:
                break
        found.append(circle[::-1])
    return found


def upward_imports(imports: list[Import]) -> list[str]:
    problems = []
    for i in imports:
        if i.target.split(".")[0] not in PACKAGES:
            continue
        a, b = layer(i.source), layer(i.target)
        if b > a:
            problems.append(f"{i.where()}: {i.source} (layer {a}, {LAYER_NAMES[a]}) imports "
                            f"{i.target} (layer {b}, {LAYER_NAMES[b]})")
        elif i.source.split(".")[0] == "jelly_msgs_py" != i.target.split(".")[0]:
            problems.append(f"{i.where()}: {i.source} imports {i.target}: the message "
                            "helpers import neither the simulation nor the analysis")
        elif (i.source.split(".")[0], i.target.split(".")[0]) == ("jelly_analysis_node",
                                                                  "jelly_sim_node"):
            problems.append(f"{i.where()}: {i.source} imports {i.target}: the analysis "
                            "needs no simulator")
    return problems


def ros_imports(imports: list[Import]) -> list[str]:
    return [f"{i.where()}: {i.source} (layer {layer(i.source)}, "
            f"{LAYER_NAMES[layer(i.source)]}) imports {i.target}"
            for i in imports if is_ros(i.target) and layer(i.source) < ROS_LAYER]


def long_modules(src: Path, modules: dict[str, Path]) -> list[str]:
    lengths = {path: len((src.parent / path).read_text().splitlines())
               for path in modules.values()}
    return [f"{path}: {n} lines" for path, n in sorted(lengths.items()) if n > MAX_LINES]


def report(title: str, problems: list[str]) -> str:
    return f"{len(problems)} {title}:\n  " + "\n  ".join(problems)


def circle_text(circle: list[Import]) -> str:
    chain = " -> ".join([i.source for i in circle] + [circle[0].source])
    return chain + "\n      " + "\n      ".join(f"{i.where()}: imports {i.target}"
                                                for i in circle)


# -- the tree ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def src(repo_root) -> Path:
    return repo_root / "src"


@pytest.fixture(scope="module")
def graph(src) -> Tree:
    return import_graph(src)


def test_the_walk_finds_every_package_and_its_imports(graph):
    modules, imports = graph.modules, graph.imports
    for name in ("jelly_sim_node", "jelly_sim_node.params", "jelly_sim_node.simulation",
                 "jelly_analysis_node.statistics", "jelly_msgs_py.topics"):
        assert name in modules
    assert {layer(m) for m in modules} == set(LAYER_NAMES)
    pairs = {(i.source, i.target) for i in imports}
    assert ("jelly_sim_node.simulation", "jelly_sim_node.params") in pairs


def test_no_import_circles(graph):
    found = cycles(graph.modules, graph.imports)
    if found:
        pytest.fail(report("import circles", [circle_text(c) for c in found]), pytrace=False)


def test_no_module_imports_a_higher_layer(graph):
    problems = upward_imports(graph.imports)
    if problems:
        pytest.fail(report("imports of a higher layer", problems), pytrace=False)


def test_only_ros_adapters_and_apps_import_ros(graph):
    problems = ros_imports(graph.imports)
    if problems:
        pytest.fail(report("ROS imports below the ROS adapters", problems), pytrace=False)


def test_no_module_over_max_lines(src, graph):
    problems = long_modules(src, graph.modules)
    if problems:
        pytest.fail(report(f"modules over {MAX_LINES} lines", problems), pytrace=False)


# -- the checks themselves, on a planted tree --------------------------------------------------

def plant(src: Path, files: dict[str, str]) -> None:
    for package in PACKAGES:
        (src / package / package).mkdir(parents=True)
        (src / package / package / "__init__.py").write_text("")
    for name, text in files.items():
        path = src / name.split("/")[0] / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_the_checks_catch_planted_circles_upward_and_ros_imports(tmp_path):
    plant(tmp_path, {
        "jelly_sim_node/physics/__init__.py": "from . import grid\n",
        "jelly_sim_node/physics/grid.py": "import numpy\n",
        "jelly_sim_node/flow/__init__.py": "",
        "jelly_sim_node/flow/a.py": "def f():\n    from .b import g\n",
        "jelly_sim_node/flow/b.py": "from jelly_sim_node.flow import a\nimport rclpy\n",
        "jelly_sim_node/params.py": "from jelly_sim_node.physics.grid import Grid\n",
        "jelly_sim_node/simulation.py": "from jelly_sim_node import params\n",
        "jelly_msgs_py/conversions.py": "from jelly_analysis_node import statistics\n"
                                        "from sensor_msgs.msg import PointCloud2\n",
        "jelly_analysis_node/statistics.py": "from jelly_sim_node import simulation\n",
    })
    tree = import_graph(tmp_path)
    modules, imports = tree.modules, tree.imports
    assert layer("jelly_sim_node.schedule") == 3  # a new module beside the loop
    circles = [[i.source for i in c] for c in cycles(modules, imports)]
    assert circles == [["jelly_sim_node.flow.a", "jelly_sim_node.flow.b"]]
    upward = upward_imports(imports)
    assert len(upward) == 3
    assert any("params.py:1: jelly_sim_node.params (layer 0, ROS-free names) imports "
               "jelly_sim_node.physics.grid (layer 1, physics)" in u for u in upward)
    assert any("conversions.py:1: jelly_msgs_py.conversions imports "
               "jelly_analysis_node.statistics" in u for u in upward)
    assert any("statistics.py:1: jelly_analysis_node.statistics imports "
               "jelly_sim_node.simulation: the analysis needs no simulator" in u for u in upward)
    ros = ros_imports(imports)
    assert len(ros) == 1 and "jelly_sim_node.flow.b (layer 2, flow) imports rclpy" in ros[0]
    (tmp_path / "jelly_sim_node/jelly_sim_node/flow/b.py").write_text("x = 1\n" * 601)
    assert long_modules(tmp_path, modules) == [
        f"{tmp_path.name}/jelly_sim_node/jelly_sim_node/flow/b.py: 601 lines"]
