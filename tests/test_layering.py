"""The package's import graph: no cycles, and no module imports a layer above its own."""

import ast
import pathlib

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "wr2l_jax"
# Lowest first; a module may import its own layer and those below it.
LAYERS = [
    {
        "tasks",
        "algorithm_table",
        "envs",
        "config_paths",
        "compile_cache",
        "sharding",
        "export",
        "cpu_safety",
        "progress",
    },
    {"coords", "estimators"},
    {"wasserstein", "episodes", "adversary", "ball_reach"},
    {"ppo"},
    {"baselines"},
    {"train"},
    {"evaluation", "gym_twin", "transfer"},
    {"bench"},
    {"cli", "stack_check"},
]


def _layer(module: str) -> int:
    top = module.split(".")[1] if module.count(".") else ""
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"{module} is in no layer of tests/test_layering.py: add it")


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: pathlib.Path) -> set[str]:
    """Modules of the package that ``path`` imports when it is imported (not inside functions or TYPE_CHECKING)."""
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        for sub in ast.walk(node) if isinstance(node, ast.If | ast.Try) else [node]:
            if isinstance(sub, ast.ImportFrom) and sub.module and sub.module.startswith("wr2l_jax"):
                found.add(sub.module)
                found.update(f"{sub.module}.{a.name}" for a in sub.names)
            elif isinstance(sub, ast.Import):
                found.update(a.name for a in sub.names if a.name.startswith("wr2l_jax"))
    return found


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {m: {i for i in _imports(p) if i in modules and i != m} for m, p in modules.items()}


def test_no_module_imports_a_higher_layer():
    upward = [
        (m, i)
        for m, deps in _graph().items()
        if m != "wr2l_jax"
        for i in deps
        if i != "wr2l_jax" and _layer(i) > _layer(m)
    ]
    assert not upward, upward


def test_the_import_graph_has_no_cycles():
    graph, state, cycles = _graph(), {}, []

    def visit(node, stack):
        state[node] = "open"
        for dep in graph[node]:
            # A package importing its own submodules (its __init__ re-exports) is not a cycle.
            if node.startswith(dep + ".") or dep.startswith(node + "."):
                continue
            if state.get(dep) == "open":
                cycles.append(stack + [dep])
            elif dep not in state:
                visit(dep, stack + [dep])
        state[node] = "done"

    for module in graph:
        if module not in state:
            visit(module, [module])
    assert not cycles, cycles
