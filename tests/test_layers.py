"""The structure stays: layers, no file-level import cycles, no private names across modules.

The import graph is read from the source (every ``import`` statement, also those inside
functions: a lazy import is still a dependency), file by file, over the whole tree.
"""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm", "agents", "fusion", "logs")

# Which parts of the project each part may import (its own modules always). ``swarm`` alone
# is the package __init__ (the version string), importable from anywhere.
ALLOWED = {
    "swarm.kernel": set(),
    "agents": {"swarm.kernel"},
    "fusion": {"swarm.kernel"},
    "logs": {"swarm.kernel", "fusion"},
    "swarm.sim": {"swarm.kernel", "agents", "fusion"},
    "swarm.runtime": {"swarm.kernel", "agents", "fusion", "logs", "swarm.sim"},
    "swarm.view": {"swarm.kernel", "fusion", "logs"},
    "swarm.bench": {"swarm.kernel", "agents", "fusion", "logs", "swarm.sim", "swarm.runtime"},
    "swarm.commands": {"swarm.kernel", "agents", "fusion", "logs", "swarm.sim",
                       "swarm.runtime", "swarm.view", "swarm.bench"},
}
COMMAND_FILES = {"swarm.cli", "swarm.__main__", "swarm.mctable"}  # the commands layer too


def module_files() -> dict[str, Path]:
    """Every module of the project and of the tests, by the name it is imported as."""
    out = {}
    for pkg in PACKAGES + ("tests",):
        for f in (ROOT / pkg).rglob("*.py"):
            rel = f.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
            if pkg == "tests" and len(parts) > 1:  # tests/ is on sys.path too (helpers, fault)
                out[".".join(parts[1:])] = f
    return out


def part_of(name: str) -> str | None:
    for part in sorted(ALLOWED, key=len, reverse=True):
        if name == part or name.startswith(part + "."):
            return part
    if name in COMMAND_FILES:
        return "swarm.commands"
    return None


def imports_of(path: Path, modules: dict[str, Path]):
    """(imported module, names taken from it, line) of every import statement in a file,
    plus (module, attribute, line) of attribute reads on imported project modules."""
    tree = ast.parse(path.read_text(), str(path))
    found = []
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in modules:
                    found.append((a.name, [], node.lineno))
                    aliases[a.asname or a.name] = a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module not in modules:
                continue
            names = []
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                if sub in modules:  # "from pkg import module"
                    found.append((sub, [], node.lineno))
                    aliases[a.asname or a.name] = sub
                else:
                    names.append(a.name)
            if names:
                found.append((node.module, names, node.lineno))
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases):
            found.append((aliases[node.value.id], [node.attr], node.lineno))
    return found


def graph():
    modules = module_files()
    edges = {}
    for name, path in modules.items():
        if path in {p for n, p in modules.items() if n != name and len(n) > len(name)}:
            continue  # the short alias of a tests/ file: counted once, under tests.*
        edges[name] = imports_of(path, modules)
    return modules, edges


def test_no_import_cycles_between_files():
    modules, edges = graph()
    files = {name: {modules[m] for m, _, _ in deps if modules[m] != modules[name]}
             for name, deps in edges.items()}
    by_path = {modules[n]: n for n in files}
    adj = {modules[n]: deps for n, deps in files.items()}
    # Tarjan's strongly connected components: any component of more than one file is a cycle
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in adj.get(v, ()):
            if w not in index:
                visit(w)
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
                cycles.append(sorted(by_path.get(p, str(p)) for p in comp))

    sys.setrecursionlimit(10000)
    for v in list(adj):
        if v not in index:
            visit(v)
    assert cycles == [], f"import cycles: {cycles}"


def test_no_module_imports_another_modules_private_names():
    modules, edges = graph()
    bad = []
    for name, deps in edges.items():
        for target, names, line in deps:
            if modules[target] == modules[name]:
                continue
            for n in names:
                if n.startswith("_") and not (n.startswith("__") and n.endswith("__")):
                    bad.append(f"{name}:{line} uses {target}.{n}")
    assert bad == [], "\n".join(bad)


def test_layers_import_only_what_is_below_them():
    modules, edges = graph()
    bad = []
    for name, deps in edges.items():
        part = part_of(name)
        if part is None:  # tests
            continue
        allowed = ALLOWED[part] | {part}
        for target, _, line in deps:
            if target == "swarm":
                continue
            other = part_of(target)
            if other not in allowed:
                bad.append(f"{name}:{line} ({part}) imports {target} ({other})")
    assert bad == [], "\n".join(bad)


def test_every_project_file_belongs_to_a_layer():
    modules, _ = graph()
    loose = [n for n in modules if n.split(".")[0] in PACKAGES and n != "swarm"
             and part_of(n) is None]
    assert loose == [], f"files outside every layer: {loose}"


def test_building_the_command_line_stays_cheap():
    """``swarm uav`` parses its arguments with the whole parser: that must not pull in the
    plotting, recording or analysis stacks (many UAV processes start at once)."""
    heavy = ("matplotlib", "rich", "mcap", "filterpy", "scipy", "pandas", "pyarrow", "dask",
             "foxglove", "google", "zenoh")
    code = ("import sys; from swarm.cli import build_parser; build_parser(); "
            f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({heavy!r})))")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]", p.stdout
