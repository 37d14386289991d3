"""`rfdnet experiments paper`: the grid answers every table, trains and scores from scratch, resumes,
runs its training under torchrun with 2 gloo ranks, and judges claims by the seed spread."""

import json

import pytest

from rfdnet.cli import main
from rfdnet.commands.experiments import BACKBONE_ORDER, DROPOUTS, SKIPS, GridScale, load_scale, plan
from rfdnet.commands.paper_tables import Stat, combine, verdict
from rfdnet.errors import InputError
from rfdnet.weights import read_metadata


@pytest.mark.parametrize("name", ["tiny", "cpu", "paper"])
def test_the_grid_answers_every_table_with_two_seeds(name):
    scale, base, _ = load_scale(name)
    runs, cells = plan(scale)
    names = [r.name for r in runs]
    assert len(names) == len(set(names)) and len(scale.seeds) >= 2
    for k, run in enumerate(runs):  # a run comes after the run it starts from
        assert run.init is None or run.init in names[:k]
        assert (run.stage == "detection") == (run.init is None)
    for seed in scale.seeds:
        by_table = {t: [c.run for c in cells if t in c.tables and c.run.seed == seed] for t in
                    ("t1", "t2", "t3", "t4", "t5", "t6", "t7")}
        assert {(r.backbone, r.stage) for r in by_table["t4"]} == {
            *((b, "joint") for b in BACKBONE_ORDER), ("votenet", "completion"),
            *((b, "detection") for b in BACKBONE_ORDER if b != "votenet")}
        assert {r.points for r in by_table["t5"]} == set(scale.points)
        assert {r.dropout for r in by_table["t6"]} == set(DROPOUTS)
        assert {r.skip for r in by_table["t7"]} == set(SKIPS) and all(r.stage == "joint" for r in by_table["t7"])
        assert {r.stage for r in by_table["t1"]} == {"completion", "joint"}
    # Each run's config is the network's with only its own factors and the scale's schedule changed.
    run = next(r for r in runs if r.skip == "points" and r.seed == scale.seeds[1])
    config = run.config(base, scale)
    assert (config.shape.skip_propagation, config.shape.num_proposals, config.train.seed) == ("points", 10, run.seed)
    assert config.train.epochs == scale.shape_epochs and config.detector.sa_mlps == base.detector.sa_mlps
    if name == "paper":
        assert (config.data.num_points, config.shape.align_to_unit_box, config.shape.detach_boxes) == (80000, False, False)
        assert config.detector.fps == "exact" and scale.detection_epochs == 240
        assert config.train.lr_step_epochs == 80 and run.config(base, scale).train.lr_decay == 0.5


def test_bad_scales_are_refused():
    with pytest.raises(InputError, match="seeds must be distinct"):
        GridScale(network="x", seeds=(0, 0))
    with pytest.raises(InputError, match="points strictly increasing"):
        GridScale(network="x", points=(3, 2, 1))
    with pytest.raises(InputError, match="points strictly increasing"):
        GridScale(network="x", points=(1, 2, 2))
    with pytest.raises(InputError, match="unknown scale 'huge'; choose one of cpu, paper, tiny"):
        load_scale("huge")


def test_a_claim_holds_only_beyond_the_seed_spread():
    assert verdict(Stat((30.0, 32.0)), Stat((20.0, 21.0))) == "holds"
    assert verdict(Stat((20.0, 21.0)), Stat((30.0, 32.0))) == "does not hold"
    # 1.5 apart on average, but the seeds of one cell span 3: within noise.
    assert verdict(Stat((30.0, 33.0)), Stat((30.0, 30.0))) == "within noise here"
    assert verdict(Stat((30.0,)), Stat((20.0, 21.0))).startswith("not judged")
    assert combine(["holds", "holds"]) == "holds"
    assert combine(["holds", "within noise here"]) == "within noise here"
    assert combine(["within noise here", "does not hold"]) == "does not hold"
    assert str(Stat((30.0, 33.0))) == "31.50 ± 1.50" and str(Stat(())) == "—"


def _grid(tmp_path, *extra):
    return main(["experiments", "paper", "--scale", "tiny", "--out", str(tmp_path / "grid"),
                 "--page", str(tmp_path / "page.md"), *extra])


def test_the_grid_trains_scores_and_resumes(tmp_path, capsys, one_thread):
    """VoteNet's w/o and w/ joint cells of one seed (3 runs), then the same after interruptions."""
    assert _grid(tmp_path, "--only", "votenet-2k-nd10-full-s0") in (None, 0)
    assert "trained 3 runs, scored 2 cells" in capsys.readouterr().out
    grid = tmp_path / "grid"
    done = {p.stem: json.loads(p.read_text()) for p in (grid / "done").glob("*.json")}
    assert set(done) == {"det-votenet-2k-s0", "completion-votenet-2k-nd10-full-s0", "joint-votenet-2k-nd10-full-s0"}
    assert not any(d["resumed"] for d in done.values())
    score = json.loads((grid / "scores" / "joint-votenet-2k-nd10-full-s0.json").read_text())
    assert 0.0 <= score["det"] <= 1.0 and set(score["iou"]) == {"16", "32", "64"}
    page = (tmp_path / "page.md").read_text()
    assert page.startswith("# The paper's analysis experiments") and "`rfdnet experiments paper --scale tiny" in page
    assert "2 of 30 cells scored" in page and "| joint training helps instance completion | 1 | not judged" in page
    assert "| w/ joint | 35.10 |" in page  # the paper's number beside ours

    detector = (grid / "runs" / "det-votenet-2k-s0" / "last.pt").stat().st_mtime_ns
    # Killed after its last checkpoint, before its record: resumed, not started over; its score kept.
    (grid / "done" / "joint-votenet-2k-nd10-full-s0.json").unlink()
    assert _grid(tmp_path, "--only", "votenet-2k-nd10-full-s0") in (None, 0)
    assert "trained 1 runs, scored 0 cells" in capsys.readouterr().out
    assert json.loads((grid / "done" / "joint-votenet-2k-nd10-full-s0.json").read_text())["resumed"]
    # Killed before its first checkpoint: that run again from scratch, to the same weights (so its
    # score stands), the rest untouched.
    completion = "completion-votenet-2k-nd10-full-s0"
    digest = read_metadata(grid / "weights" / f"{completion}.safetensors")["sha256"]
    for path in sorted((grid / "runs" / completion).iterdir()):
        path.unlink()
    (grid / "done" / f"{completion}.json").unlink()
    assert _grid(tmp_path, "--only", "votenet-2k-nd10-full-s0") in (None, 0)
    assert "trained 1 runs, scored 0 cells" in capsys.readouterr().out
    assert not json.loads((grid / "done" / f"{completion}.json").read_text())["resumed"]
    assert read_metadata(grid / "weights" / f"{completion}.safetensors")["sha256"] == digest
    assert (grid / "runs" / "det-votenet-2k-s0" / "last.pt").stat().st_mtime_ns == detector

    # The shipped weights beside the grid's cells, both ways (scored with the whole grid, not --only).
    from rfdnet.commands.experiments import GridPaths, score_shipped
    from rfdnet.commands.paper_tables import write_page

    scale, _, scale_path = load_scale("tiny")
    assert score_shipped(GridPaths(grid), scale, "cpu") == ["shipped-paper", "shipped-weights"]
    assert score_shipped(GridPaths(grid), scale, "cpu") == []  # cached
    write_page(tmp_path / "page.md", scale, scale_path, plan(scale)[1], GridPaths(grid), "rfdnet experiments ...")
    rows = [line for line in (tmp_path / "page.md").read_text().splitlines() if line.startswith("| shipped weights")]
    assert len(rows) == 4 and all("—" not in row.split("|")[-2] for row in rows)

    # Another scale in the same folder is refused with one line.
    other = tmp_path / "other.yaml"
    other.write_text((load_scale("tiny")[2]).read_text().replace("seeds: [0, 1]", "seeds: [0, 2]")
                     .replace("tiny-network.yaml", str(load_scale("tiny")[2].parent / "tiny-network.yaml")))
    assert main(["experiments", "paper", "--scale", str(other), "--out", str(grid)]) == 2
    assert "holds a grid of another scale" in capsys.readouterr().err
    # A scale without its network, and a file for --out: one line each, exit 2.
    (tmp_path / "bare.yaml").write_text("seeds: [0, 1]\n")
    assert main(["experiments", "paper", "--scale", str(tmp_path / "bare.yaml"), "--out", str(tmp_path / "x")]) == 2
    assert "missing config key 'network'" in capsys.readouterr().err
    (tmp_path / "afile").write_text("mine")
    assert main(["experiments", "paper", "--scale", "tiny", "--out", str(tmp_path / "afile")]) == 2
    assert "a file; --out takes a grid folder" in capsys.readouterr().err and (tmp_path / "afile").read_text() == "mine"


def test_training_runs_under_torchrun_with_two_gloo_ranks(tmp_path, capsys):
    """The --scale paper path on CPU: a detector trained by `torchrun --nproc_per_node 2` (DDP, gloo)."""
    assert _grid(tmp_path, "--only", "det-boxnet-2k-s0", "--nproc-per-node", "2", "--device", "cpu") in (None, 0)
    assert "trained 1 runs, scored 1 cells" in capsys.readouterr().out
    record = json.loads((tmp_path / "grid" / "done" / "det-boxnet-2k-s0.json").read_text())
    assert record["processes"] == 2 and record["epochs"] == 1
    assert (tmp_path / "grid" / "configs" / "det-boxnet-2k-s0.yaml").is_file()
    assert json.loads((tmp_path / "grid" / "scores" / "det-boxnet-2k-s0.json").read_text())["run"] == "det-boxnet-2k-s0"


def test_an_estimate_times_each_run_of_one_seed_and_trains_nothing(tmp_path, capsys, one_thread):
    assert main(["experiments", "paper", "--scale", "tiny", "--out", str(tmp_path / "grid"), "--estimate"]) in (None, 0)
    out = capsys.readouterr().out
    runs, _ = plan(load_scale("tiny")[0])
    assert all(f"{r.name}: " in out for r in runs if r.seed == 0) and "-s1: " not in out
    assert "h for the grid's 2 seeds" in out
    assert not (tmp_path / "grid" / "runs").exists() and (tmp_path / "grid" / "data" / "meta.json").is_file()
