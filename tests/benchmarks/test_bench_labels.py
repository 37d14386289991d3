"""benchmarks/labels/blendswap.csv, the reviewed labels bench_labels.py scores the name rule on."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_reviewed_table_covers_both_catalogues_with_known_labels():
    spec = importlib.util.spec_from_file_location("bench_labels", ROOT / "benchmarks" / "bench_labels.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    labels = bench.reviewed_labels()
    assert sum(c == "BlendSwap-CC-0" for c, _ in labels) == 175
    assert sum(c == "BlendSwap-CC-BY" for c, _ in labels) == 135
    assert set(labels.values()) <= set(bench.LABELS) and "other" in labels.values()
    assert labels["BlendSwap-CC-0", 118] == "chair"  # a folding chair of the Exterior category
