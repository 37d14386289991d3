"""benchmarks/bench_extras.py's rows: from the paper's method to the weights' own settings, one extra
at a time, covering every step that `--method paper` turns off."""

import dataclasses

import pytest

from rfdnet.config import InferenceConfig
from rfdnet.pipeline import with_method
from tests.benchmarks.conftest import load_benchmark

SHIPPED_LIKE = InferenceConfig(refine_boxes=True, mesh_threshold=0.65, mesh_class_thresholds=(0.7,) * 8,
                               mesh_fit_iterations=15, mesh_score_distance=0.04, floor_snap_distance=0.1,
                               mesh_upsampling_steps=1, mesh_extraction="tracked")


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("bench_extras")


def test_rows_go_from_the_paper_to_the_weights_one_extra_at_a_time(bench):
    rows = bench.rows(SHIPPED_LIKE)
    assert rows[0][2] == with_method(SHIPPED_LIKE, "paper") and rows[-1][2] == SHIPPED_LIKE
    names = [f.name for f in dataclasses.fields(InferenceConfig)]
    fields_of = {name: set(fields) for name, _, fields in bench.EXTRAS}
    for (_, _, before), (name, _, after) in zip(rows, rows[1:]):
        changed = {n for n in names if getattr(before, n) != getattr(after, n)}
        assert changed == fields_of[name]  # this row's extra and nothing else
    # Extras the weights leave off get no row: here the empty-box removal (min_box_points 0).
    assert [r[0] for r in rows[1:]] == [e[0] for e in bench.EXTRAS if e[0] != "+ empty-box removal"]
    with_removal = bench.rows(dataclasses.replace(SHIPPED_LIKE, min_box_points=5))
    assert with_removal[-1][0] == "+ empty-box removal" and with_removal[-1][2].min_box_points == 5


def test_every_step_the_paper_method_drops_has_a_row(bench):
    paper = with_method(SHIPPED_LIKE, "paper")
    dropped = {f.name for f in dataclasses.fields(InferenceConfig)
               if getattr(paper, f.name) != getattr(SHIPPED_LIKE, f.name)}
    assert dropped <= {f for _, _, fields in bench.EXTRAS for f in fields}


def test_an_extra_left_out_of_the_rows_is_an_error(bench, monkeypatch):
    monkeypatch.setattr(bench, "EXTRAS", [e for e in bench.EXTRAS if e[0] != "+ floor snap"])
    with pytest.raises(AssertionError, match="do not rebuild"):
        bench.rows(SHIPPED_LIKE)
