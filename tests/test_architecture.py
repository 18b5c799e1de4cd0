"""The layers of docs/architecture.md, enforced: every import in the package
(module level or inside a function) points to the same component or to a
lower layer, never up and never sideways into a sibling component."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "vlwip_jax"

# Bottom first. Components of one layer are siblings: neither imports the other.
LAYERS = (
    ("vlwip_jax.model", "vlwip_jax.ocp"),  # the robot; the generic solver (knows no robot)
    ("vlwip_jax",),  # the package face: re-exports of the model
    ("vlwip_jax.tasks",),
    ("vlwip_jax.controller", "vlwip_jax.viz"),
    ("vlwip_jax.sim", "vlwip_jax.control"),
    ("vlwip_jax.tuning",),
    ("vlwip_jax.experiments", "vlwip_jax.reference"),
    ("vlwip_jax.cli",),
)
LEVEL = {component: level for level, layer in enumerate(LAYERS) for component in layer}


def component_of(module: str) -> str | None:
    """The longest component that is ``module`` or a dotted prefix of it."""
    best = None
    for component in LEVEL:
        if module == component or module.startswith(component + "."):
            if best is None or len(component) > len(best):
                best = component
    return best


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every import of this package in the file;
    ``from package import name`` counts as the submodule ``name`` if there is
    one, else as the package itself."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                found.append((node.lineno, sub if _is_module(sub) else source))
    return [(line, m) for line, m in found if m == PACKAGE or m.startswith(PACKAGE + ".")]


def library_files() -> list[Path]:
    return sorted((ROOT / PACKAGE).rglob("*.py"))


def violations(path: Path) -> list[str]:
    here = component_of(module_name(path))
    out = []
    for line, target in imported_modules(path):
        there = component_of(target)
        if there is None or there == here:
            continue
        if LEVEL[there] >= LEVEL[here]:
            kind = "a sibling" if LEVEL[there] == LEVEL[here] else "a higher layer"
            out.append(f"{path.relative_to(ROOT)}:{line}: {module_name(path)} ({here}) imports "
                       f"{target} ({there}, {kind})")
    return out


def test_every_module_belongs_to_a_layer():
    unplaced = [str(p.relative_to(ROOT)) for p in library_files()
                if component_of(module_name(p)) is None]
    assert not unplaced, f"add these to LAYERS and docs/architecture.md: {unplaced}"


def test_imports_only_point_down():
    found = [v for path in library_files() for v in violations(path)]
    assert not found, "imports against the layers (docs/architecture.md):\n" + "\n".join(found)


def test_the_architecture_doc_names_every_component():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for component in LEVEL:
        if component == PACKAGE:
            continue
        short = component.removeprefix(PACKAGE + ".")
        assert f"`{short}" in doc, f"docs/architecture.md does not name {short}"


@pytest.mark.parametrize("source, target, bad", [
    ("vlwip_jax.model.dynamics", "vlwip_jax.ocp.integrators", True),  # sibling
    ("vlwip_jax.ocp.ilqr", "vlwip_jax.model.params", True),  # the solver knows no robot
    ("vlwip_jax.sim.closed_loop", "vlwip_jax.control.pd", True),  # sibling
    ("vlwip_jax.sim.closed_loop", "vlwip_jax.controller", False),
    ("vlwip_jax.tasks.jump", "vlwip_jax.ocp.problem", False),
    ("vlwip_jax.tasks.jump", "vlwip_jax.control.mpc", True),  # up
    ("vlwip_jax.control.mpc", "vlwip_jax.controller", False),  # not "control" + "ler"
])
def test_the_rule_itself(source, target, bad):
    here, there = component_of(source), component_of(target)
    assert (here != there and LEVEL[there] >= LEVEL[here]) == bad
