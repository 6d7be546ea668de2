"""Architecture rules that keep the package honest: a ROS-free core, no DDS settings in code, one version."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from setuptools import Distribution
from setuptools._distutils.core import run_setup

import surge_sil

REPO = Path(__file__).resolve().parents[2]
PACKAGE = "surge_sil"
PACKAGE_DIR = REPO / PACKAGE
CORE_DIR = PACKAGE_DIR / "core"

# Modules of the ROS runtime that the functional core must never import.
ROS_RUNTIME_MODULES = ("rclpy", "rosidl_runtime_py", "launch", "launch_ros")
ROS_INTERFACE_SUFFIXES = ("_msgs", "_srvs", "_interfaces")
# DDS scoping belongs to whoever starts the processes (tests, CI, the robot's shell), never to the package.
DDS_VARIABLES = {"ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS"}


def python_files(directory: Path) -> list[Path]:
    """Every .py file below ``directory``, sorted for stable test output."""
    return sorted(path for path in directory.rglob("*.py") if "__pycache__" not in path.parts)


def module_name(path: Path) -> str:
    """Dotted module name of a file inside the repository."""
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``source`` of ``module``, relative imports resolved."""
    package = module if is_package else module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target))
            # `from surge_sil import nodes` imports surge_sil.nodes, not just surge_sil.
            found.extend((node.lineno, f"{target}.{alias.name}") for alias in node.names)
    return found


def is_ros_runtime(module: str) -> bool:
    """True for rclpy, launch and any ROS interface (message/service) package."""
    top = module.split(".")[0]
    return top in ROS_RUNTIME_MODULES or top.endswith(ROS_INTERFACE_SUFFIXES)


#: What the core may import of the rest of the package: leaf modules without rclpy (the exit-code table,
#: the wire contract, the lazy package face) and the package metadata (`from surge_sil import __version__`).
CORE_MAY_IMPORT = (
    "surge_sil.core",
    "surge_sil.errors",
    "surge_sil.interface",
    "surge_sil._lazy",
    "surge_sil.__version__",
)


def within(module: str, packages: tuple[str, ...] | str) -> bool:
    """True when ``module`` is one of ``packages`` or inside one of them."""
    packages = (packages,) if isinstance(packages, str) else packages
    return any(module == package or module.startswith(package + ".") for package in packages)


def core_import_violations() -> list[str]:
    """Imports from surge_sil/core that reach ROS or the shell (surge_sil outside CORE_MAY_IMPORT)."""
    violations = []
    for path in python_files(CORE_DIR):
        source = path.read_text(encoding="utf-8")
        for line, module in imported_modules(source, module_name(path), path.name == "__init__.py"):
            outside_core = module.startswith("surge_sil.") and not within(module, CORE_MAY_IMPORT)
            if is_ros_runtime(module) or outside_core:
                violations.append(f"{path.relative_to(REPO)}:{line}: imports {module}")
    return violations


def test_core_imports_neither_ros_nor_the_shell() -> None:
    assert python_files(CORE_DIR), "surge_sil/core has no Python files"
    assert core_import_violations() == []


def dds_variable_writes(source: str) -> list[int]:
    """Lines of ``source`` that set one of DDS_VARIABLES in the process environment."""

    def is_environ(node: ast.AST) -> bool:
        return (isinstance(node, ast.Attribute) and node.attr == "environ") or (
            isinstance(node, ast.Name) and node.id == "environ"
        )

    def names_dds(node: ast.AST | None) -> bool:
        return isinstance(node, ast.Constant) and node.value in DDS_VARIABLES

    lines = []
    for node in ast.walk(ast.parse(source)):
        targets: list[ast.AST] = []
        if isinstance(node, ast.Assign):
            targets = list(node.targets)
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets = [node.target]
        if any(isinstance(t, ast.Subscript) and is_environ(t.value) and names_dds(t.slice) for t in targets):
            lines.append(node.lineno)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            receiver, method = node.func.value, node.func.attr
            environ_call = is_environ(receiver) and method in ("setdefault", "update", "__setitem__")
            putenv_call = method == "putenv" and isinstance(receiver, ast.Name) and receiver.id == "os"
            dict_keys = [key for arg in node.args if isinstance(arg, ast.Dict) for key in arg.keys]
            named = (
                any(names_dds(arg) for arg in node.args)
                or any(kw.arg in DDS_VARIABLES for kw in node.keywords)
                or any(names_dds(key) for key in dict_keys)
            )
            if (environ_call or putenv_call) and named:
                lines.append(node.lineno)
    return lines


def test_no_module_sets_dds_scoping_variables() -> None:
    writes = [
        f"{path.relative_to(REPO)}:{line}"
        for path in python_files(PACKAGE_DIR)
        for line in dds_variable_writes(path.read_text(encoding="utf-8"))
    ]
    assert writes == [], "the package must inherit ROS_DOMAIN_ID & co. from its environment, not set them"


def test_architecture_scans_detect_what_they_forbid() -> None:
    """The scanners above find forbidden imports and environment writes when they are there."""
    source = (
        "import os\nimport rclpy\nfrom ..nodes import plant_node\nfrom geometry_msgs.msg import Twist\n"
        "os.environ['ROS_DOMAIN_ID'] = '3'\nos.environ.setdefault('ROS_LOCALHOST_ONLY', '1')\n"
        "os.environ.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})\nos.environ['HOME'] = '/'\n"
    )
    modules = [module for _, module in imported_modules(source, "surge_sil.core.sample")]
    assert {"rclpy", "surge_sil.nodes", "surge_sil.nodes.plant_node", "geometry_msgs.msg"} <= set(modules)
    assert all(map(is_ros_runtime, ("rclpy", "geometry_msgs.msg", "std_srvs.srv", "launch_ros.actions")))
    assert not is_ros_runtime("ament_index_python.packages")
    assert dds_variable_writes(source) == [5, 6, 7]
    optional = "try:\n    import dask\nexcept (OSError, ImportError):\n    dask = None\nfrom mcap import x\n"
    assert hard_imports(source + optional) == {"os", "rclpy", "geometry_msgs", "mcap"}


@pytest.fixture(scope="module")
def setup_distribution() -> Distribution:
    """The Distribution that setup.py builds, read without running any command."""
    cwd = os.getcwd()
    os.chdir(REPO)
    try:
        return run_setup(str(REPO / "setup.py"), stop_after="init")
    finally:
        os.chdir(cwd)


def test_versions_agree(setup_distribution: Distribution) -> None:
    package_xml_version = ElementTree.parse(REPO / "package.xml").getroot().findtext("version")
    assert package_xml_version == setup_distribution.get_version() == surge_sil.__version__


def entry_point_specs(setup_distribution: Distribution, group: str) -> dict[str, str]:
    """Map name -> 'module:attribute' of one entry-point group declared in setup.py."""
    specs = {}
    for line in setup_distribution.entry_points[group]:
        name, _, target = (part.strip() for part in line.partition("="))
        specs[name] = target
    return specs


@pytest.mark.parametrize("group", ["console_scripts", "surge_sil.controllers"])
def test_entry_points_resolve_to_callables(setup_distribution: Distribution, group: str) -> None:
    broken = []
    for name, target in entry_point_specs(setup_distribution, group).items():
        module_path, _, attribute = target.partition(":")
        try:
            value = getattr(importlib.import_module(module_path), attribute)
        except (ImportError, AttributeError) as error:
            broken.append(f"{name} = {target}: {type(error).__name__}: {error}")
            continue
        if not callable(value):
            broken.append(f"{name} = {target}: not callable")
    assert broken == []


def test_installed_entry_points_match_setup_py(setup_distribution: Distribution) -> None:
    """A stale install hides new executables; re-run `pip install -e .` when this fails."""
    installed = importlib.metadata.distribution("surge_sil").entry_points
    for group in ("console_scripts", "surge_sil.controllers"):
        declared = entry_point_specs(setup_distribution, group)
        found = {ep.name: ep.value for ep in installed if ep.group == group}
        assert found == declared, f"installed {group} differ from setup.py: reinstall the package"


LAUNCH_FILE = REPO / "launch" / "sil.launch.py"


def launch_file_tree() -> ast.Module:
    """The launch file, byte-compiled whole and parsed (it imports launch/launch_ros, absent here)."""
    source = LAUNCH_FILE.read_text(encoding="utf-8")
    compile(source, str(LAUNCH_FILE), "exec")
    return ast.parse(source)


def launch_assignments(tree: ast.Module) -> dict[str, ast.expr]:
    """Module-level ``NAME = value`` statements of the launch file."""
    return {
        node.targets[0].id: node.value
        for node in tree.body
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
    }


def test_launch_file_starts_installed_executables(setup_distribution: Distribution) -> None:
    from surge_sil.core.config import CONFIG_FILES
    from surge_sil.graph.launch_arguments import LAUNCH_ARGUMENTS
    from surge_sil.graph.launcher import NODES

    tree = launch_file_tree()
    constants = launch_assignments(tree)
    console_scripts = entry_point_specs(setup_distribution, "console_scripts")
    # The launch file takes its arguments, checks, nodes and wiring from the package, computing none itself.
    imports = (node for node in ast.walk(tree) if isinstance(node, ast.ImportFrom))
    imported = {alias.name for node in imports for alias in node.names}
    assert {"LAUNCH_ARGUMENTS", "run_spec_from_arguments", "launch_parameters", "CONFIG_FILES"} <= imported
    assert not {"GRAPH_NODES", "READERS_PER_OUTPUT", "LAUNCH_ARGUMENTS"} & set(constants)
    assert set(NODES) <= set(console_scripts)
    assert all((REPO / "config" / name).is_file() for name in CONFIG_FILES)
    defaults = {argument.name: argument.default for argument in LAUNCH_ARGUMENTS}
    required = {"controller": "mrc", "scenario": "noise_wave", "seed": "0", "mode": "lockstep"}
    assert {name: defaults[name] for name in required} == required


def string_constants(tree: ast.AST) -> set[str]:
    """Every string literal in a syntax tree."""
    constants = (node for node in ast.walk(tree) if isinstance(node, ast.Constant))
    return {node.value for node in constants if isinstance(node.value, str)}


def test_launch_file_parameters_are_ones_the_nodes_declare() -> None:
    """Each parameter the graph's table (launch file and ``surge-sil run``) gives a node is one it declares.

    Declared means named in the node's module or in the shared node modules (base, parameters, the
    controller's I/O), or a run-metadata field (the recorder declares those from RunMetadata).
    """
    from surge_sil.core.config import default_config_files, load_config
    from surge_sil.graph.launcher import RunSpec, node_parameters
    from surge_sil.interface import RunMetadata

    files = default_config_files()
    config = load_config(files)
    spec = RunSpec(config, tuple(files), "noise_wave", "mrc", REPO / "x")
    sections = node_parameters(spec, REPO / "report.json")
    shared_modules = ("base", "parameters", "controller_io")
    sources = ((PACKAGE_DIR / "nodes" / f"{name}.py").read_text() for name in shared_modules)
    shared = set().union(*(string_constants(ast.parse(source)) for source in sources))
    common = set(sections.pop("**")) - {"use_sim_time"}  # for every node; each must be declared by some node
    undeclared = {}
    for executable, parameters in sections.items():
        module = PACKAGE_DIR / "nodes" / f"{executable}.py"
        declared = string_constants(ast.parse(module.read_text(encoding="utf-8"))) | shared
        if executable == "recorder_node":
            declared |= set(RunMetadata.names())
        common -= declared
        missing = set(parameters) - declared
        if missing:
            undeclared[executable] = sorted(missing)
    assert len(sections) == 6 and undeclared == {} and common == set()


IMPORT_ERRORS = {"ImportError", "ModuleNotFoundError"}


def catches_import_error(handler: ast.ExceptHandler) -> bool:
    """True for ``except ImportError`` (alone or in a tuple): the import above it is optional."""
    caught = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any(isinstance(name, ast.Name) and name.id in IMPORT_ERRORS for name in caught)


def hard_imports(source: str) -> set[str]:
    """Top-level modules a file imports, leaving out optional imports (guarded by ``except ImportError``)."""
    tree = ast.parse(source)
    guarded: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(catches_import_error(handler) for handler in node.handlers):
            guarded.update(id(inner) for statement in node.body for inner in ast.walk(statement))
    modules = set()
    for node in ast.walk(tree):
        if id(node) in guarded:
            continue
        if isinstance(node, ast.Import):
            modules.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            modules.add(node.module.split(".")[0])
    return modules


def requirement_closure(requirements: list[str]) -> set[str]:
    """Normalised names of the distributions the requirements install, their dependencies included."""
    names: set[str] = set()
    seen: set[tuple[str, tuple[str, ...]]] = set()
    pending = [Requirement(text) for text in requirements]
    while pending:
        requirement = pending.pop()
        key = (canonicalize_name(requirement.name), tuple(sorted(requirement.extras)))
        if key in seen:
            continue
        seen.add(key)
        names.add(key[0])
        environments = [{"extra": extra} for extra in key[1]] or [{"extra": ""}]
        for text in importlib.metadata.requires(requirement.name) or []:
            dependency = Requirement(text)
            if dependency.marker is None or any(dependency.marker.evaluate(env) for env in environments):
                pending.append(dependency)
    return names


@pytest.mark.parametrize(("folder", "extras"), [("surge_sil", ("jazzy",)), ("test", ("jazzy", "test"))])
def test_every_imported_library_is_a_declared_requirement(
    setup_distribution: Distribution, folder: str, extras: tuple[str, ...]
) -> None:
    """A module imported without a guard must come from install_requires (or the extras the folder needs)."""
    requirements = list(setup_distribution.install_requires)
    requirements += [text for extra in extras for text in setup_distribution.extras_require[extra]]
    declared = requirement_closure(requirements)
    providers = importlib.metadata.packages_distributions()
    files = python_files(REPO / folder)
    local_modules = {path.stem for path in files} | {folder}  # test helpers imported by their file name
    not_third_party = set(sys.stdlib_module_names) | {PACKAGE} | local_modules
    undeclared: dict[str, list[str]] = {}
    for path in files:
        for module in hard_imports(path.read_text(encoding="utf-8")) - not_third_party:
            dists = {canonicalize_name(dist) for dist in providers.get(module, [])}
            if not dists & declared:
                undeclared.setdefault(module, sorted(dists) or ["<not installed>"])
    assert undeclared == {}, "add these to setup.py (module: distributions that provide it)"


# --- the package's import graph ----------------------------------------------------------------------

LAUNCH_DIR = REPO / "launch"


def package_modules() -> dict[str, Path]:
    """Every module of surge_sil by dotted name (a package by its own name, for its __init__.py)."""
    return {module_name(path): path for path in python_files(PACKAGE_DIR)}


def import_graph(modules: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """Module -> the package modules it imports, function-level imports included.

    ``from X import Y`` imports module X.Y when there is one, else X; a parent package counts only where
    it is named (importing X.Y runs X/__init__.py first, but that is no cycle while X does not import X.Y).
    """
    modules = package_modules() if modules is None else modules
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        targets: set[str] = set()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for alias in node.names:
                    targets.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
        graph[module] = {target for target in targets if target in modules and target != module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (as a path that returns to its start) per strongly connected component (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(component)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return [shortest_cycle(graph, component) for component in components]


def shortest_cycle(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest cycle through the first member of ``component`` (breadth-first, inside it)."""
    start = min(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for target in sorted(graph[node] & component):
                if target == start:
                    return [*paths[node], start]
                if target not in paths:
                    paths[target] = [*paths[node], target]
                    following.append(target)
        frontier = following
    raise AssertionError(f"no cycle through {start}")  # a component of two or more always has one


def top_level(module: str) -> str:
    """The part of surge_sil a module is in: its subpackage (surge_sil.nodes) or itself (surge_sil.errors)."""
    return ".".join(module.split(".")[:2])


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Top-level part -> the other top-level parts its modules import."""
    parts: dict[str, set[str]] = {}
    for module, targets in graph.items():
        parts.setdefault(top_level(module), set()).update(
            top_level(target) for target in targets if top_level(target) != top_level(module)
        )
    return parts


def describe(found: list[list[str]]) -> list[str]:
    return [" -> ".join(cycle) for cycle in found]


def test_no_import_cycle_between_modules() -> None:
    assert describe(cycles(import_graph())) == []


def test_no_import_cycle_between_packages() -> None:
    assert describe(cycles(package_graph(import_graph()))) == []


#: Package -> packages it must never import (the shell's layers; the core's rule is above).
FORBIDDEN_IMPORTS = {
    "surge_sil.nodes": ("surge_sil.replay", "surge_sil.graph", "surge_sil.cli"),
    "surge_sil.bags": ("surge_sil.nodes", "surge_sil.graph", "surge_sil.replay", "surge_sil.cli"),
}
#: Leaves that every layer may import: they import nothing of surge_sil but themselves (and the lazy-face
#: helper, itself a leaf).
LEAVES = ("surge_sil.errors", "surge_sil.interface", "surge_sil.formatting", "surge_sil._lazy")
LAZY_FACE = "surge_sil._lazy"


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """``importer imports target`` for every import FORBIDDEN_IMPORTS or LEAVES rule out."""
    found = []
    for module, targets in sorted(graph.items()):
        for package, forbidden in FORBIDDEN_IMPORTS.items():
            if within(module, package):
                found += [f"{module} imports {t}" for t in sorted(targets) if within(t, forbidden)]
        leaf = next((leaf for leaf in LEAVES if within(module, leaf)), None)
        if leaf is not None:
            found += [
                f"{module} imports {t}" for t in sorted(targets) if not within(t, leaf) and t != LAZY_FACE
            ]
    return found


def test_layers_import_only_downwards() -> None:
    assert layer_violations(import_graph()) == []


def test_import_graph_scans_find_cycles_and_layer_breaks(tmp_path: Path) -> None:
    """The graph sees function-level and relative imports; cycles and forbidden imports are reported."""
    files = {
        "surge_sil/__init__.py": "",
        "surge_sil/nodes/__init__.py": "",
        "surge_sil/nodes/a.py": "def f():\n    from surge_sil.replay import b\n",
        "surge_sil/replay/__init__.py": "",
        "surge_sil/replay/b.py": "from ..nodes.a import f\nfrom surge_sil.replay import c\n",
        "surge_sil/replay/c.py": "import surge_sil.replay.b\n",
        "surge_sil/errors.py": "from surge_sil.replay import c\n",
    }
    modules = {}
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        modules[".".join(Path(name).with_suffix("").parts).removesuffix(".__init__")] = path
    graph = import_graph(modules)
    assert graph["surge_sil.nodes.a"] == {"surge_sil.replay.b"}
    assert graph["surge_sil.replay.b"] == {"surge_sil.nodes.a", "surge_sil.replay.c"}
    assert describe(cycles(graph)) == ["surge_sil.nodes.a -> surge_sil.replay.b -> surge_sil.nodes.a"]
    assert describe(cycles(package_graph(graph))) == [
        "surge_sil.nodes -> surge_sil.replay -> surge_sil.nodes"
    ]
    assert layer_violations(graph) == [
        "surge_sil.errors imports surge_sil.replay.c",
        "surge_sil.nodes.a imports surge_sil.replay.b",
    ]


# --- one spelling of each wire fact ------------------------------------------------------------------

INTERFACE_DIR = PACKAGE_DIR / "interface"
#: A ROS message type as written in code: package/msg/Name of a real interface package.
MESSAGE_TYPE = r"[a-z][a-z0-9_]*_(?:msgs|interfaces)/msg/[A-Z]\w*"


def wire_fact_pattern() -> re.Pattern[str]:
    """Any topic name, message type or run-metadata key, as a token inside a string."""
    from surge_sil.interface import TOPICS, RunMetadata

    others = [re.escape(topic.name) for topic in TOPICS if not topic.name.startswith("/surge/")]
    topics = [r"/surge/\w+", *others]  # any bench topic, a new one included
    keys = [re.escape(RunMetadata.key(name)) for name in RunMetadata.names()]
    return re.compile(rf"(?<![\w/])(?:{'|'.join(topics)}|{MESSAGE_TYPE}|{'|'.join(keys)})(?![\w/])")


def docstring_nodes(tree: ast.AST) -> set[int]:
    """The ids of the docstring constants of a module, its classes and functions (documentation, not code)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                found.add(id(first.value))
    return found


def wire_literals(source: str, pattern: re.Pattern[str]) -> list[tuple[int, str]]:
    """(line, fact) of each wire fact spelled in a string literal or f-string part (docstrings aside)."""
    tree = ast.parse(source)
    skipped = docstring_nodes(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skipped:
            found += [(node.lineno, match) for match in pattern.findall(node.value)]
    return sorted(found)


def test_each_wire_fact_is_spelled_only_in_the_interface() -> None:
    """Topic names, message types and ``surge_sil.*`` metadata keys: one home, surge_sil/interface/."""
    pattern = wire_fact_pattern()
    files = [path for path in python_files(PACKAGE_DIR) if INTERFACE_DIR not in path.parents]
    files += python_files(LAUNCH_DIR)
    spelled = [
        f"{path.relative_to(REPO)}:{line}: {fact}"
        for path in files
        for line, fact in wire_literals(path.read_text(encoding="utf-8"), pattern)
    ]
    assert spelled == [], "import these from surge_sil.interface"


def test_wire_fact_scan_finds_literals_and_skips_docs() -> None:
    source = (
        '"""Reads /surge/true_speed."""\n'
        'A = "/surge/reference"\nB = f"no topic /clock in {x}"\nC = "geometry_msgs/msg/TwistStamped"\n'
        'D = {"surge_sil.window": 1, "surge_sil.controllers": 2, "surge_sil.nodes.plant_node": 3}\n'
        'E = "/surge/new_topic"\nF = "/clockwork pkg/msg/Name"\n'
        'def f():\n    """Publishes /surge/thrust_cmd."""\n'
    )
    assert wire_literals(source, wire_fact_pattern()) == [
        (2, "/surge/reference"),
        (3, "/clock"),
        (4, "geometry_msgs/msg/TwistStamped"),
        (5, "surge_sil.window"),
        (6, "/surge/new_topic"),
    ]


# --- package faces -------------------------------------------------------------------------------------

FACES = (
    "surge_sil",
    "surge_sil.interface",
    "surge_sil.core",
    "surge_sil.bags",
    "surge_sil.analysis",
    "surge_sil.tuning",
    "surge_sil.cli",
)


@pytest.mark.parametrize("package", FACES)
def test_package_face_names_resolve(package: str) -> None:
    face = importlib.import_module(package)
    assert face.__all__ and len(set(face.__all__)) == len(face.__all__)
    assert [name for name in face.__all__ if not hasattr(face, name)] == []


def test_faces_and_the_cli_load_no_heavy_library_until_used() -> None:
    """``import surge_sil.core`` or ``surge_sil.bags.errors`` must not cost scipy's or rosbags' start-up."""
    probe = (
        "import sys\n"
        + "".join(f"import {package}\n" for package in FACES)
        + "import surge_sil.bags.errors, surge_sil.core.errors, surge_sil.tuning.errors\n"
        "print(sorted(m for m in ('scipy', 'rosbags', 'matplotlib', 'rclpy', 'yaml') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_surge_sil_run_starts_its_fork_server_before_it_imports_numpy() -> None:
    """``surge-sil run`` spawns the fork server first thing: its own imports up to then stay light."""
    probe = (
        "import sys\nimport surge_sil.cli.run, surge_sil.graph.launcher\n"
        "print(sorted(m for m in ('numpy', 'scipy', 'rosbags', 'rclpy') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
