"""The packages' structure (issue 31), read from the source with `ast`, nothing imported:

- layering: `safflower_cli` (the commands) -> `agents` -> `safflower_env` -> `perception`; no module imports
  a package above its own;
- no import cycle between modules, counting imports inside functions as edges (a function-local import
  hides a cycle from Python, not from this graph);
- argparse only in the command package, and no dispatch through `importlib.import_module` / `__import__`;
- a function-local import only of an optional or heavy dependency that is in `LAZY_DEPENDENCIES`, with a
  comment on its line (or the line above) saying why; the one exception is the command table
  (`safflower_cli/main.py`), which imports a subcommand's module only when that subcommand runs;
- short units in the libraries `safflower_env` and `perception`: no function over `MAX_FUNCTION_LINES` and no
  file over `MAX_FILE_LINES` lines of code (docstrings not counted: the env's class docstring is its manual).
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("perception", "safflower_env", "agents", "safflower_cli")
"""The packages, lowest first: each may import those before it, never those after."""
COMMAND_PACKAGE = "safflower_cli"
LAZY_DEPENDENCIES = frozenset(
    {
        "ray",  # scale-out (`safflower dataset --ray`, the RLlib backend)
        "tree",  # dm-tree, RLlib's (the `rllib` extra)
        "viser",  # the 3-D web viewer
        "minari",  # episode datasets (`safflower record`)
        "matplotlib",  # figures only
        "imageio",  # videos only
        "torch",  # the networks (heavy; the picking rule and the env's oracle path run without it)
        "stable_baselines3",  # the agents' trainer (heavy)
        "mujoco",  # the simulator, kept out of the modules that only describe a scene
        "open3d",  # heavy; cloud files and preprocessing only
        "pandas",  # SB3's progress.csv only
        "PIL",  # pictures only
        "trimesh",  # heavy: a user's OBJ / STL mesh only
        "scipy.optimize",  # heavy (0.6 s to import): the camera-centre search only
    }
)
"""Modules (and their submodules) a function may import lazily (each such import carries a comment)."""
LAZY_PROJECT_MODULES = frozenset({"perception.segment"})
"""Project modules a function may import lazily: the front of a heavy dependency (torch) that a command
needs only on some paths (`eval-picking --gt-labels` runs without it)."""
LAZY_COMMAND_TABLE = "safflower_cli.main"
"""The one module that imports project modules inside a function: the subcommand table."""


@cache
def modules() -> dict[str, Path]:
    """Every module of the packages: dotted name -> file."""
    found = {}
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


@cache
def tree(name: str) -> ast.Module:
    return ast.parse(modules()[name].read_text(), filename=str(modules()[name]))


def _resolve(name: str, node: ast.ImportFrom) -> str:
    """The absolute module a `from ... import` names (relative imports resolved against `name`)."""
    if not node.level:
        return node.module or ""
    is_package = modules()[name].name == "__init__.py"
    base = name.split(".")[: len(name.split(".")) - node.level + (1 if is_package else 0)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _project_module(dotted: str) -> str | None:
    """The deepest project module `dotted` names (a function or class in it names the module)."""
    parts = dotted.split(".")
    while parts:
        if ".".join(parts) in modules():
            return ".".join(parts)
        parts.pop()
    return None


def imports(name: str) -> list[tuple[ast.stmt, list[str], bool]]:
    """(statement, imported dotted names, inside a function) for every import statement of a module."""
    out = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inside = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.append((child, [a.name for a in child.names], in_function))
            elif isinstance(child, ast.ImportFrom):
                base = _resolve(name, child)
                out.append((child, [base, *(f"{base}.{a.name}" for a in child.names)], in_function))
            visit(child, inside)

    visit(tree(name), False)
    return out


def _type_checking_only(name: str) -> set[int]:
    """Line numbers of imports under `if TYPE_CHECKING:` (no edge at run time)."""
    lines = set()
    for node in ast.walk(tree(name)):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            for sub in node.body:
                for inner in ast.walk(sub):
                    if isinstance(inner, (ast.Import, ast.ImportFrom)):
                        lines.add(inner.lineno)
    return lines


@cache
def graph() -> dict[str, set[str]]:
    """module -> the project modules it imports (module level and inside functions)."""
    edges: dict[str, set[str]] = {}
    for name in modules():
        skip = _type_checking_only(name)
        targets = set()
        for node, names, _ in imports(name):
            if node.lineno in skip:
                continue
            for dotted in names[1:] if isinstance(node, ast.ImportFrom) else names:
                target = _project_module(dotted)
                if target is not None and target != name:
                    targets.add(target)
        edges[name] = targets
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    return found


def test_the_graph_sees_every_package_and_function_local_imports():
    edges = graph()
    assert {n.split(".")[0] for n in edges} == set(LAYERS)
    assert "perception.pipeline" in edges["perception.user_cloud"]  # a module-level import
    # a function-local import is an edge too (the command table's lazy subcommand imports)
    assert "safflower_cli.segment" in edges["safflower_cli.main"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_between_modules():
    assert cycles(graph()) == []


def test_packages_import_only_the_layers_below_them():
    upward = [
        f"{source} imports {target}"
        for source, targets in graph().items()
        for target in sorted(targets)
        if LAYERS.index(target.split(".")[0]) > LAYERS.index(source.split(".")[0])
    ]
    assert upward == []


def test_argparse_and_command_dispatch_live_only_in_the_command_package():
    found = []
    for name in modules():
        for node, names, _ in imports(name):
            if "argparse" in names and not name.startswith(COMMAND_PACKAGE):
                found.append(f"{name}:{node.lineno} imports argparse")
        for node in ast.walk(tree(name)):
            if isinstance(node, ast.Call) and ast.unparse(node.func) in (
                "importlib.import_module",
                "import_module",
                "__import__",
            ):
                found.append(f"{name}:{node.lineno} dispatches through {ast.unparse(node.func)}")
    assert found == []


def test_function_local_imports_only_of_optional_heavy_dependencies_with_a_comment():
    bad = []
    for name in modules():
        lines = modules()[name].read_text().splitlines()
        for node, names, in_function in imports(name):
            if not in_function:
                continue
            top = names[0].split(".")[0]
            if name == LAZY_COMMAND_TABLE and top == COMMAND_PACKAGE:
                ok = True
            else:
                ok = any(names[0] == d or names[0].startswith(d + ".") for d in LAZY_DEPENDENCIES)
                ok = ok or names[0] in LAZY_PROJECT_MODULES
            own = lines[node.lineno - 1 : node.end_lineno or node.lineno]
            above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
            commented = any("#" in line for line in own) or above.startswith("#")
            if not (ok and commented):
                why = "not an optional heavy dependency" if not ok else "no comment saying why"
                bad.append(f"{modules()[name].relative_to(ROOT)}:{node.lineno} {names[0]}: {why}")
    assert bad == []


MAX_FUNCTION_LINES = 80
MAX_FILE_LINES = 600
SHORT_UNIT_PACKAGES = ("safflower_env", "perception")


def _docstring_lines(node: ast.AST) -> int:
    """Lines of `node`'s own docstring (0 without one)."""
    body = getattr(node, "body", None)
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        if isinstance(body[0].value.value, str):
            return body[0].end_lineno - body[0].lineno + 1
    return 0


def test_functions_and_files_of_the_libraries_are_short():
    long_functions, long_files = [], []
    for name, path in modules().items():
        if not name.startswith(SHORT_UNIT_PACKAGES):
            continue
        source = path.read_text()
        tree = ast.parse(source)
        defs = [
            n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
        ]
        code = len(source.splitlines()) - _docstring_lines(tree) - sum(_docstring_lines(n) for n in defs)
        if code > MAX_FILE_LINES:
            long_files.append(f"{name}: {code} lines of code")
        for node in defs:
            if isinstance(node, ast.ClassDef):
                continue
            lines = node.end_lineno - node.lineno + 1 - _docstring_lines(node)
            if lines > MAX_FUNCTION_LINES:
                long_functions.append(f"{name}.{node.name}: {lines} lines")
    assert not long_functions, long_functions
    assert not long_files, long_files
