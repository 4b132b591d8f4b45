"""The layout of docs/architecture.md holds: every module is listed, the packages import one way only (each from
itself and the packages below it, in data-flow order), the top-level commands are thin, module-level imports form
no cycle, only the trainer's own entry point and benchmarks import learn/train.py, nothing outside env/swarm.py
reaches into SwarmEnv's private members, and the Gymnasium front end stays light."""

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "swarm_ppo"
MODULES = {p: "swarm_ppo." + ".".join(p.relative_to(PACKAGE).with_suffix("").parts) for p in PACKAGE.rglob("*.py")}
# The packages in data-flow order (docs/architecture.md): a module may import its own package and those before it.
FLOORS = ("core", "planning", "maps", "env", "control", "learn", "evaluation", "figures", "gym", "bench")
# `python -m swarm_ppo.<name>`: thin top-level modules, each only the entry point of the module of that name
COMMANDS = {"train": "learn", "imitate": "learn", "evaluate": "evaluation", "replay": "evaluation", "plot": "figures",
            "curves": "figures", "aggregate": "figures", "generate": "maps", "scenarios": "maps"}


def _imports(path: Path, top_level_only: bool) -> set[str]:
    """swarm_ppo modules that `path` imports (module-level statements only, or anywhere)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("swarm_ppo")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("swarm_ppo"):
            found.add(node.module)
            # `from swarm_ppo import dataset` imports the module swarm_ppo.maps.dataset
            found |= {f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in MODULES.values()}
    return {m for m in found if m in MODULES.values()}


def _docstring_only(path: Path) -> bool:
    body = ast.parse(path.read_text()).body
    return path.name == "__init__.py" and all(isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)
                                               for n in body)


def test_every_module_is_in_the_architecture_doc():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    listed = set(re.findall(r"`([\w/]+\.py)`", doc))
    # a package's __init__.py that holds only its docstring is the package's row heading, not a module
    missing = [str(p.relative_to(PACKAGE)) for p in MODULES if not _docstring_only(p)
               if str(p.relative_to(PACKAGE)) not in listed]
    assert not missing, f"modules missing from docs/architecture.md: {missing}"
    stale = [name for name in listed if not (PACKAGE / name).is_file() and not (ROOT / name).is_file()
             and not name.startswith(("conf/", "tests/"))]
    assert not stale, f"docs/architecture.md lists modules that do not exist: {stale}"


def _floor(module: str) -> int:
    """The floor of a module's package; the top-level commands stand above every package."""
    top = module.split(".")[1]
    return FLOORS.index(top) if top in FLOORS else len(FLOORS)


def test_packages_import_only_their_own_and_those_below():
    """Every import, module-level or inside a function, points down the floors (or stays in its package)."""
    upward = [f"{name} -> {dep}" for path, name in MODULES.items() for dep in _imports(path, top_level_only=False)
              if _floor(dep) > _floor(name)]
    assert not upward, upward
    tops = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__"}
    assert tops == {"gym", *COMMANDS}, tops  # nothing else lives at the top: every concept has its package


def test_the_commands_are_thin_entry_points():
    for name, package in COMMANDS.items():
        path = PACKAGE / f"{name}.py"
        assert _imports(path, top_level_only=False) == {f"swarm_ppo.{package}.{name}"}, name
        assert len(path.read_text().splitlines()) <= 10, name


def test_module_level_imports_have_no_cycle():
    graph = {name: _imports(path, top_level_only=True) - {name} for path, name in MODULES.items()}
    state: dict[str, str] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                raise AssertionError("import cycle: " + " -> ".join([*trail[trail.index(nxt):], nxt]))
            if nxt not in state:
                visit(nxt, [*trail, nxt])
        state[node] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_only_the_trainer_benchmarks_import_train():
    importers = {name for path, name in MODULES.items()
                 if name != "swarm_ppo.learn.train" and "swarm_ppo.learn.train" in _imports(path, top_level_only=False)}
    assert importers <= {"swarm_ppo.train", "swarm_ppo.bench.train", "swarm_ppo.bench.vs_sb3"}, importers


def test_nothing_outside_env_touches_private_members_of_the_env():
    """Attributes of a SwarmEnv reached through names like `env`, `swarm` or `self.env`."""
    pattern = re.compile(r"\b(?:env|swarm|single|one_env)\._[a-z]\w*")
    offenders = []
    for path in [*MODULES, *ROOT.joinpath("tests").glob("*.py")]:
        if path in (PACKAGE / "env" / "swarm.py", ROOT / "tests" / "test_architecture.py"):
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            for match in pattern.findall(line):
                offenders.append(f"{path.relative_to(ROOT)}:{number}: {match}")
    # gym's adapters keep their own `_shown` state; `env` there is the Gymnasium wrapper, not a SwarmEnv
    offenders = [o for o in offenders if not o.endswith("env._shown")]
    assert not offenders, offenders
    subclasses = [p for p in MODULES if re.search(r"class \w+\((?:env\.)?SwarmEnv\)", p.read_text())]
    assert not subclasses, subclasses


def test_gym_imports_neither_the_trainer_nor_matplotlib():
    code = "import sys, swarm_ppo.gym; print([m for m in ('swarm_ppo.learn.train', 'matplotlib') if m in sys.modules])"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert loaded.stdout.strip() == "[]", loaded.stdout
