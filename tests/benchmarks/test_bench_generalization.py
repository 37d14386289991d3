"""benchmarks/bench_generalization.py's bookkeeping: which cells are unseen, and the goal table."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.benchmarks.conftest import load_benchmark

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("bench_generalization")


def test_unseen_axes_follow_the_factors(bench):
    sets = {t.name: t for t in bench.TEST_SETS}
    shipped = bench.TRAINING["shipped"].factors
    assert sets["mixed"].factors.unseen_by(shipped) == []
    assert sets["cc0"].factors.unseen_by(shipped) == []          # both catalogues were in its training
    assert sets["tripod"].factors.unseen_by(shipped) == ["sensors"]
    assert sets["scatter"].factors.unseen_by(shipped) == ["layouts"]
    assert sets["all-new"].factors.unseen_by(shipped) == ["sensors", "layouts"]
    no_ccby = bench.Factors(frozenset({"procedural", "BlendSwap-CC-0"}))
    assert sets["ccby"].factors.unseen_by(no_ccby) == ["furniture"]
    assert sets["mixed"].factors.unseen_by(no_ccby) == ["furniture"]


def test_every_set_has_its_own_seed_and_a_known_layout(bench):
    from rfdnet.data.synth.dataset import SENSORS
    from rfdnet.data.synth.room import LAYOUTS

    assert len({t.name for t in bench.TEST_SETS}) == len(bench.TEST_SETS)
    assert all(t.layout in LAYOUTS and t.sensor in SENSORS for t in bench.TEST_SETS)
    # No recipe trains or tunes on rooms of the test or kept-aside seeds.
    seeds = [int(s) for p in (ROOT / "recipes").rglob("*") if p.is_file()
             for s in re.findall(r"--seed (\d+)", p.read_text())]
    assert seeds and all(s < bench.TEST_SEEDS for s in seeds)


def test_the_goal_table_marks_cells_beyond_a_tenth(bench):
    def cell(det, comp):
        return {"det": det, "comp": comp, "iou32": 0.5, "seconds": 1.0, "counts": {"scenes": 2, "gt_objects": 9}}

    sets = [t for t in bench.TEST_SETS if t.name in ("mixed", "tripod", "scatter")]
    cells = {("shipped", "mixed"): cell(0.80, 0.50), ("shipped", "tripod"): cell(0.65, 0.45),
             ("shipped", "scatter"): cell(0.75, 0.41)}
    page = bench.report({"shipped": "w.safetensors"}, sets, cells, "python benchmarks/bench_generalization.py", 1.0)
    assert page.splitlines()[2] == "`python benchmarks/bench_generalization.py`"
    assert "| shipped | tripod | -0.150 | -0.050 | no |" in page
    assert "| shipped | scatter | -0.050 | -0.090 | yes |" in page
    assert "| shipped | mixed |" not in page  # home is no goal row
    assert "0.800 / 0.500 / 0.500 (home)" in page


def test_bad_arguments_get_one_line(tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_generalization.py"), "--lib", "x",
                             "--model", "nobody=w.safetensors"], capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().count("\n") == 0
