"""The package's import graph: no cycles, and no module imports a layer above its own."""

import ast
import pathlib
import subprocess
import sys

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
        "xla_cpu_options",
        "progress",
        "traced",
    },
    {"coords", "estimators"},
    {"wasserstein", "episodes", "adversary", "ball_reach", "learner"},
    {"initial_ball"},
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


def _imports(path: pathlib.Path, modules: set[str], type_checking: bool) -> set[str]:
    """Modules of the package that ``path`` imports when it is imported (not inside functions), with those under
    ``if TYPE_CHECKING:`` where ``type_checking``. ``from package import name`` is an import of the submodule
    ``package.name`` where there is one, else of ``package``."""
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test) and not type_checking:
            continue
        for sub in ast.walk(node) if isinstance(node, ast.If | ast.Try) else [node]:
            if isinstance(sub, ast.ImportFrom) and sub.module and sub.module.startswith("wr2l_jax"):
                found.update(
                    f"{sub.module}.{a.name}" if f"{sub.module}.{a.name}" in modules else sub.module for a in sub.names
                )
            elif isinstance(sub, ast.Import):
                found.update(a.name for a in sub.names if a.name.startswith("wr2l_jax"))
    return found


def _graph(type_checking: bool = False) -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {
        m: {i for i in _imports(p, set(modules), type_checking) if i in modules and i != m} for m, p in modules.items()
    }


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
    """No cycle at all: type-only imports count (a cycle through them is still a knot in the design), and so does a
    package whose submodule imports names from the package's ``__init__``."""
    graph, state, cycles = _graph(type_checking=True), {}, []

    def visit(node, stack):
        state[node] = "open"
        for dep in graph[node]:
            if state.get(dep) == "open":
                cycles.append(stack[stack.index(dep) :] + [dep])
            elif dep not in state:
                visit(dep, stack + [dep])
        state[node] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not cycles, cycles


def test_a_config_is_built_without_importing_a_learner():
    """A configuration needs each algorithm's config type, preset and shapes rule, not its learner: building and
    reading back a baseline's config imports no learner module (the trainer imports it, lazily)."""
    code = (
        "import sys\n"
        "from wr2l_jax.train.config import TrainConfig, preset\n"
        "for algo in ('ddpg', 'pr-mdp', 'trpo', 'rarl', 'epopt-traj'):\n"
        "    TrainConfig.from_json(preset('cartpole', 'smoke', algo=algo).to_json())\n"
        "print(' '.join(m for m in sys.modules if m.startswith('wr2l_jax.baselines.')))\n"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    learners = {"ddpg", "action_robust", "trpo", "rarl", "epopt"}
    assert not learners & {m.rsplit(".", 1)[1] for m in loaded}, loaded
