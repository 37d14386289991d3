"""The package's layers import one way: a module imports only its own layer and those above it."""

import ast
from pathlib import Path

import rfdnet

PACKAGE = Path(rfdnet.__file__).parent

# DESIGN.md's order: geometry/ops -> data -> model -> mesh -> pipeline/eval -> train -> api/commands -> cli.
LAYERS = (
    ("rfdnet.errors", "rfdnet.fileio", "rfdnet.classes", "rfdnet.config", "rfdnet.timing"),
    ("rfdnet.geometry", "rfdnet.ops"),
    ("rfdnet.data",),
    ("rfdnet.model",),
    ("rfdnet.mesh",),
    ("rfdnet.detections", "rfdnet.weights", "rfdnet.pipeline"),
    ("rfdnet.eval",),
    ("rfdnet.train",),
    ("rfdnet.viz",),
    ("rfdnet.api", "rfdnet.commands", "rfdnet.serve"),
    ("rfdnet.cli",),
)


def layer_of(module: str) -> int:
    for index, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return index
    raise AssertionError(f"{module} is in no layer; add it to LAYERS (and DESIGN.md)")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set[str]:
    """Every rfdnet module `path` imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("rfdnet."))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "rfdnet":
            for alias in node.names:  # `from rfdnet.train import checkpoint` names a module too
                candidate = f"{node.module}.{alias.name}"
                sub = PACKAGE.parent.joinpath(*candidate.split("."))
                found.add(candidate if sub.with_suffix(".py").is_file() or sub.is_dir() else node.module)
    return found - {"rfdnet"}


def test_no_module_imports_a_later_layer():
    sources = [p for p in PACKAGE.rglob("*.py") if p != PACKAGE / "__init__.py"]
    assert len(sources) > 50
    back_edges = [f"{module_name(path)} imports {target}"
                  for path in sources for target in sorted(imported_modules(path))
                  if layer_of(target) > layer_of(module_name(path))]
    assert back_edges == []


def test_the_network_imports_nothing_of_the_test_time_steps():
    for path in (PACKAGE / "model").glob("*.py"):
        assert not any(t.startswith(("rfdnet.mesh", "rfdnet.pipeline", "rfdnet.geometry.floor"))
                       for t in imported_modules(path)), path.name


def test_layer_check_sees_a_back_import(tmp_path):
    """The check itself: an import from a later layer, even inside a function, is found."""
    source = tmp_path / "probe.py"
    source.write_text("def f():\n    from rfdnet.pipeline import reconstruct\n    from rfdnet import api\n")
    assert imported_modules(source) == {"rfdnet.pipeline", "rfdnet.api"}
    assert layer_of("rfdnet.pipeline") > layer_of("rfdnet.model.rfdnet")
