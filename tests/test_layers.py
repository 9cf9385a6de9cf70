"""The import rule (docs/ARCHITECTURE.md, "Floors"): read from the source, every import counted.

Every module of the project's Python packages is parsed and every ``import`` / ``from ... import``
in it is collected with ``ast.walk`` -- function-local (lazy) imports included, so a lazy import
cannot hide an edge of the graph. Then:

- floor 0 (pure cores: flight physics, timer logic, design mathematics, bag library) imports
  neither rclpy nor a ROS message package, nor argparse, nor matplotlib, nor a module of a higher
  floor; ``nrv_timers.core`` and ``nrv_bag`` import nothing of this project at all;
- floor 1 (the ROS layer: nodes, the contract, start-up, heartbeats) is the only importer of rclpy
  and of the ROS message packages; it imports no tool;
- floor 2 (the tools) may import anything below, but not rclpy directly;
- the packages form a DAG with exactly the allowed edges, and package.xml declares every ROS
  package and every NRV package a package's modules import (and no NRV package cycle);
- no module sets the matplotlib backend at import time (only command entry points do);
- the modules form a DAG (no import cycle, function-local imports counted: a lazy import does not
  break a cycle, it hides it);
- no module uses another module's private names: ``from m import _x``, ``m._x`` of an imported
  project module, or ``obj._x`` where ``_x`` is a private member of a class of another module;
- a function-local import of a project or third-party module keeps a heavy import off a
  command's start-up and says so (``# lazy: keeps casadi off start-up``); one the module loads
  at start-up anyway is at the top.
"""
from __future__ import annotations

import ast
import dataclasses
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("nrv_bag", "nrv_timers", "nrv_ros", "nrv_sim", "nrv_design", "nrv")

CORE, ROS, TOOLS = 0, 1, 2
FLOOR_NAME = {CORE: "core", ROS: "ROS layer", TOOLS: "tools"}

#: modules at a package's root that are NOT on its floor-0 core: the user-facing `python -m`
#: command paths that stay where users type them (docs/ARCHITECTURE.md)
ROOT_TOOLS = {"nrv_sim.__main__", "nrv_sim.montecarlo", "nrv_design.optimize", "nrv_design.certify"}

#: allowed package -> package imports (the DAG; the arrows of the floor diagram)
ALLOWED_PACKAGE_DEPS = {
    "nrv_bag": set(),
    "nrv_ros": set(),
    "nrv_timers": {"nrv_ros"},
    "nrv_sim": {"nrv_timers", "nrv_ros", "nrv_bag"},
    "nrv_design": {"nrv_sim", "nrv_timers", "nrv_ros"},
    "nrv": {"nrv_sim", "nrv_design", "nrv_timers", "nrv_ros", "nrv_bag"},
}
#: ament package -> the top-level Python packages it installs (nrv is installed by pip only)
AMENT_INSTALLS = {"nrv_timers": ("nrv_timers",), "nrv_ros": ("nrv_ros",),
                  "nrv_sim": ("nrv_sim", "nrv_bag"), "nrv_design": ("nrv_design",)}
#: imported top-level module -> its rosdep key, for everything package.xml must declare
ROSDEP = {"rclpy": "rclpy", "nrv_msgs": "nrv_msgs", "std_msgs": "std_msgs",
          "builtin_interfaces": "builtin_interfaces", "rosgraph_msgs": "rosgraph_msgs",
          "launch": "launch", "launch_ros": "launch_ros", "ament_index_python": "ament_index_python",
          "numpy": "python3-numpy", "scipy": "python3-scipy", "numba": "python3-numba", "yaml": "python3-yaml",
          "matplotlib": "python3-matplotlib"}
ROS_RUNTIME = {"rclpy", "nrv_msgs", "std_msgs", "builtin_interfaces", "rosgraph_msgs", "launch",
               "launch_ros", "ament_index_python"}
NOT_IN_CORE = ROS_RUNTIME | {"argparse", "matplotlib"}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            if "__pycache__" in p.parts:
                continue
            out[module_name(p)] = p
    return out


MODULES = all_modules()


def floor_of(mod: str) -> int:
    parts = mod.split(".")
    if mod.startswith("nrv_sim.launch"):
        return ROS                       # the launch file (launch_ros)
    if parts[0] == "nrv" or mod in ROOT_TOOLS or "tools" in parts[1:]:
        return TOOLS
    if parts[0] == "nrv_ros" or "ros" in parts[1:]:
        return ROS
    return CORE


def imports_of(mod: str, path: Path) -> list[tuple[str, int]]:
    """(absolute imported module, line) for every import statement anywhere in the module."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                b = base[:len(base) - (node.level - 1)]
                target = ".".join(b + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((target, node.lineno))
            # "from pkg import submodule": the submodule is the edge
            for a in node.names:
                if f"{target}.{a.name}" in MODULES:
                    out.append((f"{target}.{a.name}", node.lineno))
    return out


GRAPH = {m: imports_of(m, p) for m, p in MODULES.items()}


def test_every_module_is_parsed():
    assert len(MODULES) > 50
    assert "nrv_sim.batch" in MODULES and "nrv_sim.ros.sim_node" in MODULES


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_import_rule(mod):
    floor = floor_of(mod)
    bad = []
    for target, line in GRAPH[mod]:
        top = target.split(".")[0]
        where = f"{MODULES[mod].relative_to(ROOT)}:{line}: imports {target}"
        if floor == CORE and top in NOT_IN_CORE:
            bad.append(f"{where} (a pure core never imports {top})")
        if floor == TOOLS and top in ROS_RUNTIME:
            bad.append(f"{where} (a tool reaches ROS through the ROS layer only)")
        if target in MODULES or top in PACKAGES:
            if target in MODULES and floor_of(target) > floor:
                bad.append(f"{where} ({FLOOR_NAME[floor]} imports {FLOOR_NAME[floor_of(target)]})")
            pkg = mod.split(".")[0]
            if top != pkg and top not in ALLOWED_PACKAGE_DEPS[pkg]:
                bad.append(f"{where} (package {pkg} may not depend on {top})")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("mod", ["nrv_timers.core"] + sorted(m for m in MODULES if m.startswith("nrv_bag")))
def test_leaf_cores_import_nothing_of_ours(mod):
    ours = [t for t, _ in GRAPH[mod] if t.split(".")[0] in PACKAGES and t.split(".")[0] != mod.split(".")[0]]
    ours += [t for t, _ in GRAPH[mod] if mod == "nrv_timers.core" and t.startswith("nrv_timers")]
    assert not ours, f"{mod} imports {ours}"


def package_graph() -> dict[str, set[str]]:
    g = {p: set() for p in PACKAGES}
    for mod, edges in GRAPH.items():
        for target, _ in edges:
            top = target.split(".")[0]
            if top in PACKAGES and top != mod.split(".")[0]:
                g[mod.split(".")[0]].add(top)
    return g


def _acyclic(g: dict[str, set[str]]) -> list[str] | None:
    """A cycle (list of nodes) if the graph has one, else None."""
    state: dict[str, int] = {}

    def visit(n, path):
        state[n] = 1
        for m in sorted(g.get(n, ())):
            if state.get(m) == 1:
                return path + [n, m]
            if m not in state:
                c = visit(m, path + [n])
                if c:
                    return c
        state[n] = 2
        return None

    for n in sorted(g):
        if n not in state:
            c = visit(n, [])
            if c:
                return c
    return None


def test_no_package_cycle_in_the_imports():
    g = package_graph()
    assert _acyclic(g) is None, _acyclic(g)
    for pkg, deps in g.items():
        assert deps <= ALLOWED_PACKAGE_DEPS[pkg], (pkg, deps - ALLOWED_PACKAGE_DEPS[pkg])


def exec_depends(ament_pkg: str) -> set[str]:
    tree = ET.parse(ROOT / "ros2_ws" / "src" / ament_pkg / "package.xml")
    return {e.text.strip() for tag in ("exec_depend", "depend") for e in tree.getroot().iter(tag)}


@pytest.mark.parametrize("ament_pkg", sorted(AMENT_INSTALLS))
def test_package_xml_declares_every_real_dependency(ament_pkg):
    need = set()
    for mod, edges in GRAPH.items():
        if mod.split(".")[0] not in AMENT_INSTALLS[ament_pkg]:
            continue
        for target, _ in edges:
            top = target.split(".")[0]
            if top in ROSDEP:
                need.add(ROSDEP[top])
            elif top in PACKAGES and top not in AMENT_INSTALLS[ament_pkg]:
                need.add(next(a for a, pys in AMENT_INSTALLS.items() if top in pys))
    missing = need - exec_depends(ament_pkg)
    assert not missing, f"ros2_ws/src/{ament_pkg}/package.xml lacks exec_depend {sorted(missing)}"


def test_no_package_cycle_in_package_xml():
    g = {p: {d for d in exec_depends(p) if d in AMENT_INSTALLS} for p in AMENT_INSTALLS}
    assert _acyclic(g) is None, _acyclic(g)


def test_no_module_sets_the_matplotlib_backend_at_import():
    """``matplotlib.use`` only inside functions (the command entry points), never at module level."""
    bad = []
    for mod, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for node in tree.body:
            for sub in ast.walk(node) if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) else ():
                if (isinstance(sub, ast.Call) and isinstance(sub.func, ast.Attribute) and sub.func.attr == "use"
                        and getattr(sub.func.value, "id", None) == "matplotlib"):
                    bad.append(f"{path.relative_to(ROOT)}:{sub.lineno}")
    assert not bad, bad


def test_importing_the_plot_modules_keeps_the_backend():
    code = ("import matplotlib; matplotlib.use('svg'); import nrv_sim.tools.plots, nrv_design.tools.maps, "
            "nrv_sim.tools.analyze; print(matplotlib.get_backend())")
    import subprocess
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "svg"


def test_the_copies_of_the_paper_design_point_agree():
    """nrv_sim.paper is the one source; the two copies the floors cannot import it into agree."""
    import yaml

    from nrv_sim import paper
    from nrv_sim.config import DEFAULT_MISSION
    from nrv_timers.core import TimerSettings
    d = paper.PAPER_DESIGN
    doc = yaml.safe_load(DEFAULT_MISSION.read_text())
    assert doc["initial"]["flight_path_angle_deg"] == d["gamma0_deg"]
    assert doc["initial"]["altitude_ft"] == paper.PAPER_ENTRY["altitude_ft"]
    assert doc["initial"]["velocity_fps"] == paper.PAPER_ENTRY["velocity_fps"]
    assert {k: doc["timer"][k] for k in ("threshold_g", "t_sep_s", "t_cd_s")} == {
        k: d[k] for k in ("threshold_g", "t_sep_s", "t_cd_s")}
    ts = TimerSettings()
    assert (ts.threshold_g, ts.t_sep_s, ts.t_cd_s) == (d["threshold_g"], d["t_sep_s"], d["t_cd_s"])
    from nrv_design.core import PAPER
    assert PAPER.as_dict() == {k: float(v) for k, v in d.items()}


# ------------------------------------------------- the simulator / flight-software boundary

#: the flight software: the timer logic and its settings (core), the settings' command-line options
#: every command shares (options), the timer node
FLIGHT_SOFTWARE_MODULES = {"nrv_timers", "nrv_timers.core", "nrv_timers.options", "nrv_timers.ros",
                           "nrv_timers.ros.timer_node"}


def test_the_flight_software_package_holds_the_timer_logic_and_its_node_only():
    """The timer logic, its settings (and their options) and its node; the g-switch, the
    accelerometer and the offline wiring of switch and timer are simulation
    (nrv_sim.gswitch, nrv_sim.accelerometer, nrv_sim.onboard, their models nrv_sim.hardware)."""
    assert {m for m in MODULES if m.split(".")[0] == "nrv_timers"} == FLIGHT_SOFTWARE_MODULES
    for m in ("nrv_sim.gswitch", "nrv_sim.accelerometer", "nrv_sim.onboard", "nrv_sim.hardware"):
        assert m in MODULES and floor_of(m) == CORE


def _identifiers(path: Path) -> set[str]:
    """Every name the code of a module uses or defines (names, attributes, arguments, keywords),
    its strings and comments aside."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Name):
            out.add(node.id)
        elif isinstance(node, ast.Attribute):
            out.add(node.attr)
        elif isinstance(node, ast.arg):
            out.add(node.arg)
        elif isinstance(node, ast.keyword) and node.arg:
            out.add(node.arg)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out.add(node.name)
    return out


@pytest.mark.parametrize("mod", sorted(FLIGHT_SOFTWARE_MODULES))
def test_the_flight_software_knows_no_switch_or_accelerometer_field(mod):
    """The timer logic's hardware is its clock (ClockModel): no module of nrv_timers names a field
    of the switch model in its code (the timer node refuses those names as parameters: strings)."""
    from nrv_sim.hardware import SWITCH_FIELDS, HardwareModel, SwitchModel
    from nrv_timers.core import CLOCK_FIELDS, ClockModel
    assert tuple(f.name for f in dataclasses.fields(ClockModel)) == CLOCK_FIELDS
    assert tuple(f.name for f in dataclasses.fields(SwitchModel)) == SWITCH_FIELDS
    assert tuple(f.name for f in dataclasses.fields(HardwareModel)) == CLOCK_FIELDS + SWITCH_FIELDS
    used = _identifiers(MODULES[mod]) & set(SWITCH_FIELDS)
    assert not used, f"{mod} names the switch's fields {sorted(used)}"


# ----------------------------------------------------------------------------- module cycles
def _deepest_module(name: str | None) -> str | None:
    """The project module a dotted name lands in (``a.b.C`` -> ``a.b``), None if not ours."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _resolve_from(mod: str, node: ast.ImportFrom) -> str | None:
    is_pkg = MODULES[mod].name == "__init__.py"
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    if node.level:
        b = base[:len(base) - (node.level - 1)]
        return ".".join(b + ([node.module] if node.module else []))
    return node.module


def module_edges(mod: str, tree: ast.AST) -> dict[str, int]:
    """Project module -> first line, for every import anywhere in ``mod`` (function-local ones
    too). ``from pkg import sub`` is an edge to ``pkg.sub`` only; an edge goes to the module
    named, not to its parent packages."""
    out: dict[str, int] = {}

    def add(target, line):
        t = _deepest_module(target)
        if t is not None and t != mod:
            out.setdefault(t, line)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve_from(mod, node)
            if not target or target.split(".")[0] not in PACKAGES:
                continue
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES]
            for sm in subs:
                add(sm, node.lineno)
            if len(subs) < len(node.names):
                add(target, node.lineno)
    return out


TREES = {m: ast.parse(p.read_text(), str(p)) for m, p in MODULES.items()}
MODULE_GRAPH = {m: module_edges(m, t) for m, t in TREES.items()}


def module_cycles(g: dict[str, dict[str, int]]) -> list[list[str]]:
    """Every strongly connected component of more than one module (Tarjan), each as one cycle
    through it (``[a, b, ..., a]``)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))
    for v in sorted(g):
        if v not in index:
            strong(v)
    cycles = []
    for comp in comps:              # one cycle through the component, from its first module
        inside = set(comp)
        start, path, seen = comp[0], [comp[0]], {comp[0]}
        while True:
            nxt = sorted(w for w in g[path[-1]] if w in inside)
            back = [w for w in nxt if w == start]
            if back and len(path) > 1:
                cycles.append(path + [start])
                break
            fresh = [w for w in nxt if w not in seen]
            if not fresh:           # a dead end inside the component: the component as found
                cycles.append(comp + [comp[0]])
                break
            path.append(fresh[0])
            seen.add(fresh[0])
    return cycles


def test_no_module_cycle():
    """The modules form a DAG, function-local imports counted: what two modules share lives in a
    module below both (docs/ARCHITECTURE.md, "One form per concept")."""
    cycles = module_cycles(MODULE_GRAPH)
    msg = []
    for c in cycles:
        msg.append(" -> ".join(c) + "   (" + ", ".join(
            f"{MODULES[a].relative_to(ROOT)}:{MODULE_GRAPH[a][b]}" for a, b in zip(c, c[1:])) + ")")
    assert not cycles, "import cycles among the project's modules:\n" + "\n".join(msg)


# ----------------------------------------------------------------------------- private names
def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _class_private_members(tree: ast.AST) -> set[str]:
    """The private names a module's classes define: methods, class attributes, ``self._x = ``."""
    out = set()
    for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
        for n in ast.walk(cls):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and _private(n.name):
                out.add(n.name)
            elif isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store) and _private(n.attr):
                out.add(n.attr)
            elif isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store) and _private(n.id):
                out.add(n.id)
    return out


CLASS_PRIVATE = {m: _class_private_members(t) for m, t in TREES.items()}


def private_uses(mod: str, tree: ast.AST) -> list[str]:
    """``file:line: what`` for every private name of another project module that ``mod`` uses."""
    where = MODULES[mod].relative_to(ROOT)
    bad = []
    bound: dict[str, str] = {}          # local name -> the project module it is
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = _resolve_from(mod, node)
            if not target or target.split(".")[0] not in PACKAGES:
                continue
            for a in node.names:
                if f"{target}.{a.name}" in MODULES:
                    bound[a.asname or a.name] = f"{target}.{a.name}"
                elif _private(a.name) and _deepest_module(target) != mod:
                    bad.append(f"{where}:{node.lineno}: from {target} import {a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES:
                    if a.asname:
                        bound[a.asname] = a.name
                    else:
                        bound.setdefault(a.name.split(".")[0], a.name.split(".")[0])
    others = set().union(*(CLASS_PRIVATE[m] for m in MODULES if m != mod)) - CLASS_PRIVATE[mod]
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and _private(node.attr)):
            continue
        chain, v = [], node.value
        while isinstance(v, ast.Attribute):
            chain.append(v.attr)
            v = v.value
        if isinstance(v, ast.Name) and v.id in bound:
            full = ".".join([bound[v.id], *reversed(chain)])
            if full in MODULES:
                if full != mod:
                    bad.append(f"{where}:{node.lineno}: {ast.unparse(node)} (a private name of {full})")
                continue
        if isinstance(v, ast.Name) and v.id in ("self", "cls") and not chain:
            continue
        if node.attr in others:
            owners = sorted(m for m in MODULES if node.attr in CLASS_PRIVATE[m])
            bad.append(f"{where}:{node.lineno}: {ast.unparse(node)} (a private member of a class of "
                       f"{', '.join(owners)})")
    return bad


def test_no_private_name_across_modules():
    """A name with a leading underscore stays in its module: what another module needs is public
    (named for what it is) or lives where it is used."""
    bad = [b for m, t in TREES.items() for b in private_uses(m, t)]
    assert not bad, "private names used across modules:\n" + "\n".join(bad)


# ----------------------------------------------------------------------------- function-local imports
STDLIB = set(sys.stdlib_module_names)

#: modules the lazy-import rule skips. The kernel's own: numba's submodules imported where used
#: (numba is loaded by then), and a kernel unit's source is the compiled cache's fingerprint.
LAZY_RULE_EXEMPT = {"nrv_sim.kernel", "nrv_sim.kernel.layout"}
#: modules whose function-local imports are not reviewed yet (this list only shrinks): three
#: files another change is rewriting now (the simulation / flight-software split, the option
#: parsing), to be done when it lands
LAZY_RULE_NOT_YET = {"nrv_sim.designfile", "nrv_sim.ros.sim_node", "nrv_design.optimize"}


def _top_level_imports(mod: str, tree: ast.Module) -> list[ast.stmt]:
    """The import statements a module runs when it is imported (not inside a def or class)."""
    out = []
    for node in tree.body:
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out += [n for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))]
    return out


def _imported_names(mod: str, node) -> list[str]:
    """The dotted module names an import statement loads (``from m import x``: ``m``, and
    ``m.x`` when that is one of our modules)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    target = _resolve_from(mod, node) or ""
    subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES]
    return subs + ([target] if len(subs) < len(node.names) else [])


def _startup_closure() -> dict[str, set[str]]:
    """Per project module: every dotted module name its import loads (its top-level imports and
    theirs, transitively; third-party names as written)."""
    direct = {m: {n for node in _top_level_imports(m, t) for n in _imported_names(m, node)}
              for m, t in TREES.items()}
    closure: dict[str, set[str]] = {}

    def visit(m, stack=()):
        if m in closure:
            return closure[m]
        out = set()
        for n in direct.get(m, ()):
            out.add(n)
            own = _deepest_module(n)
            if own is not None and own != m and own not in stack:
                out |= visit(own, stack + (m,))
        closure[m] = out
        return out
    for m in TREES:
        visit(m)
    return closure


def test_function_local_imports_say_why():
    """A function-local import of a project or third-party module keeps a heavy import (rclpy, a
    message package, casadi, matplotlib, the numba kernel, dask, scipy, pyarrow, ...) off a
    command's start-up, and says so on its line (``# lazy: keeps casadi off start-up``, or a
    comment line just above); one the module loads at start-up anyway belongs at the top."""
    closure = _startup_closure()
    bad = []
    for mod, tree in TREES.items():
        if mod in LAZY_RULE_EXEMPT | LAZY_RULE_NOT_YET:
            continue
        lines = MODULES[mod].read_text().split("\n")
        top = {id(n) for n in _top_level_imports(mod, tree)}
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)) or id(node) in top:
                continue
            names = [n for n in _imported_names(mod, node) if n and n.split(".")[0] not in STDLIB | {"__future__"}]
            if not names:
                continue
            where = f"{MODULES[mod].relative_to(ROOT)}:{node.lineno}"
            loaded = [n for n in names if n in closure[mod] or n == mod]
            if loaded:
                bad.append(f"{where}: {', '.join(loaded)} is loaded when {mod} is: import it at the top")
                continue
            above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
            if "# lazy:" not in lines[node.lineno - 1] and not above.startswith("# lazy:"):
                bad.append(f"{where}: a function-local import of {names[0]} without '# lazy: keeps ... off start-up'")
    assert not bad, "function-local imports:\n" + "\n".join(bad)


def test_the_lazy_rule_lists_name_modules():
    assert (LAZY_RULE_EXEMPT | LAZY_RULE_NOT_YET) <= set(MODULES), (LAZY_RULE_EXEMPT | LAZY_RULE_NOT_YET) - set(MODULES)
