import json

import pytest

from rfdnet.cli import main
from rfdnet.commands.bench import STAGES, run_bench
from rfdnet.errors import InputError
from tests.api.test_api import write_tiny_weights


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    path = tmp_path_factory.mktemp("w") / "tiny.safetensors"
    write_tiny_weights(path)
    return path


def test_bench_times_every_stage_of_both_sweeps(tmp_path, weights, capsys):
    out = tmp_path / "bench"
    rows = run_bench(out, weights=weights, resolutions=(32,), object_counts=(1, 3), point_counts=(2000, 4000),
                     command="rfdnet bench --test")
    assert [(r.sweep, r.objects if r.sweep == "objects" else r.points) for r in rows] == [
        ("objects", 1), ("objects", 3), ("points", 2000), ("points", 4000)]
    for row in rows:
        assert set(row.seconds) == set(STAGES) and all(s >= 0 for s in row.seconds.values())
        assert row.seconds["detector"] > 0 and row.seconds["decoder queries"] > 0 and row.seconds["export"] > 0
        assert row.decoder_queries >= row.objects * 33**3  # at least the dense 32^3 grid of each object
        assert row.decoder_gflops > 0 and row.peak_rss_mb > 0
    # The objects sweep feeds the weights' num_points; the points sweep each count.
    assert rows[0].points == 1024 and rows[3].points == 4000
    assert rows[1].decoder_queries > rows[0].decoder_queries
    assert sorted(p.name for p in out.iterdir()) == ["bench.json", "objects.png", "points.png", "report.md"]
    saved = json.loads((out / "bench.json").read_text())
    assert len(saved["rows"]) == 4 and saved["rows"][2]["points"] == 2000 and saved["gemm_peak_gflops"] > 0
    report = (out / "report.md").read_text()
    assert report.splitlines()[2].startswith("`rfdnet bench --test` on ")
    assert report.count("| 1 | ") == 1 and "| 4,000 | " in report
    assert "decoder queries" not in capsys.readouterr().err


def test_bench_refuses_before_any_work(tmp_path, weights, capsys):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "mine.txt").write_text("keep")
    with pytest.raises(InputError, match="exists"):
        run_bench(tmp_path / "taken", weights=weights)
    assert (tmp_path / "taken" / "mine.txt").read_text() == "keep"
    with pytest.raises(InputError, match="resolution"):
        run_bench(tmp_path / "new", weights=weights, resolutions=(16,))
    assert not (tmp_path / "new").exists()
    with pytest.raises(SystemExit) as exit_info:
        main(["bench", "--out", str(tmp_path / "x"), "--resolutions", "48"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "32, 64 or 128" in err
