"""The benchmark scripts import `_common` from their own folder, as a script run puts it on sys.path."""

import sys
from pathlib import Path

BENCHMARKS = str(Path(__file__).resolve().parents[2] / "benchmarks")
if BENCHMARKS not in sys.path:
    sys.path.insert(0, BENCHMARKS)


def load_benchmark(name: str):
    """The script benchmarks/<name>.py as a module (registered, so that its dataclasses resolve)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, Path(BENCHMARKS) / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
