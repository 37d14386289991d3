"""Reliability of the data engine and the readers, each check with its number of cases and failures.

    python benchmarks/bench_reliability.py --lib data/cad_lib [--shapes 2000] [--cases 20000] \
        [--out docs/results/reliability.md]

1. Watertight and right: `--shapes` procedural shapes (every class and the distractors in turn, each
   also through `rfdnet synth --randomize`'s warp), the shape files `rfdnet synth` writes for
   WRITTEN_SEEDS read back, and every shape of the CAD library `--lib`: a
   watertight, consistently wound mesh of positive volume; and on every LABEL_EVERY-th shape (every
   CAD one) its occupancy labels against a ray-parity test of its mesh (trimesh `contains`) on the
   samples more than BAND metres from its surface.
2. Libraries with missing classes: the library restricted to BlendSwap-CC-0 (no bathtub): CAD only
   must refuse before writing anything; mixed must fall back to procedural bathtubs and record it.
3. Interrupted work: `rfdnet synth` killed (SIGKILL) after its first scene, and `rfdnet shapes import`
   after its first shape, each run again, give the bytes of an uninterrupted run (the import's log
   of attempts aside: it records when each ran).
4. Fuzzed readers: benchmarks/bench_readers.py's `--cases` seeded mutations of every reader kind;
   each must end parsed or as one InputError line, within 10 s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from _common import publish

from rfdnet.classes import NUM_CLASSES
from rfdnet.data.scene import load_shape, load_shape_mesh, read_meta
from rfdnet.data.shapes.library import read_index
from rfdnet.data.synth.dataset import SynthConfig, generate_dataset
from rfdnet.data.synth.furniture import make_distractor, make_furniture
from rfdnet.data.synth.randomize import RandomizeConfig, deform_shape
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.mesh.simplify import is_closed, point_mesh_distance
from rfdnet.model.precision import cpu_description

ROOT = Path(__file__).resolve().parents[1]
BAND = 0.01  # metres: labels are checked on samples farther than this from the surface
AGREEMENT = 0.995  # the share of those labels a shape must get right
LABEL_EVERY = 10
WRITTEN_SEEDS = (11, 4242, 90817)  # rfdnet synth seeds whose written shape files are read back


def closed(mesh: trimesh.Trimesh) -> bool:
    """A solid's boundary (rfdnet.mesh.simplify.is_closed) enclosing a positive volume."""
    return is_closed(mesh.vertices, mesh.faces) and mesh.volume > 0


def label_agreement(mesh: trimesh.Trimesh, points: np.ndarray, occupancies: np.ndarray, size: np.ndarray) -> float:
    """Share of the labels off the BAND that a ray-parity test of `mesh` repeats; points and mesh in
    the canonical frame, distances to the surface in metres through the object's `size` (3,)."""
    scale = np.asarray(size, dtype=np.float64)
    distance = point_mesh_distance(points * scale, mesh.vertices * scale, mesh.faces)
    off = distance > BAND
    if not off.any():
        return 1.0
    return float(np.mean(mesh.contains(points[off]) == occupancies[off].astype(bool)))


def survey_procedural(count: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    warp = RandomizeConfig()
    failures = {"plain": [], "warped": []}
    agreements = []
    for i in range(count):
        class_id = i % (NUM_CLASSES + 1)
        shape = make_distractor(rng) if class_id == NUM_CLASSES else make_furniture(class_id, rng)
        for name, s in (("plain", shape), ("warped", deform_shape(shape, rng, warp))):
            if not closed(s.mesh):
                failures[name].append(f"{s.kind} (shape {i})")
            if name == "plain" and s.samples is not None and i % LABEL_EVERY == 0:
                agreements.append(label_agreement(s.mesh, s.samples.points, s.samples.occupancies, s.size))
    return {"shapes": count, "failures": failures, "agreements": agreements}


def survey_written(folder: Path, seeds: tuple[int, ...] = WRITTEN_SEEDS) -> dict:
    """The shape meshes `rfdnet synth --scenes 6 --points 20000` writes for each seed, read back."""
    failures, count = [], 0
    for seed in seeds:
        root = folder / f"written-{seed}"
        generate_dataset(root, SynthConfig(num_scenes=6, seed=seed, num_points=20000), workers=1)
        for path in sorted((root / "shapes").glob("*.ply")):
            count += 1
            if not closed(trimesh.load(path, force="mesh", process=False)):
                failures.append(f"{path.stem} (seed {seed})")
    return {"shapes": count, "seeds": seeds, "failures": failures}


def survey_library(lib: str) -> dict:
    entries = read_index(lib)
    failures, agreements = [], []
    for entry in entries:
        mesh = load_shape_mesh(lib, entry["id"])
        if not closed(mesh):
            failures.append(entry["id"])
        if int(entry["class_id"]) >= 0:
            samples = load_shape(lib, entry["id"])
            agreements.append(label_agreement(mesh, samples.points, samples.occupancies, np.asarray(entry["size_m"])))
    return {"shapes": len(entries), "failures": failures, "agreements": agreements}


def missing_classes(lib: str, folder: Path) -> dict:
    base = SynthConfig(num_scenes=2, seed=5, num_points=3000, shape_library=lib, library_keep=("catalog=BlendSwap-CC-0",))
    cad_only = folder / "cad-only"
    try:
        generate_dataset(cad_only, dataclasses.replace(base, cad_fraction=1.0), workers=1)
        refused, message = False, ""
    except InputError as exc:
        refused, message = True, str(exc)
    wrote = cad_only.exists() and any(cad_only.rglob("*"))
    mixed = folder / "mixed"
    generate_dataset(mixed, base, workers=1)
    fallback = read_meta(mixed)["params"].get("procedural_fallback", [])
    return {"refused": refused, "message": message, "wrote_anything": wrote, "fallback": fallback}


def _digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _killed_and_run_again(command: list[str], folder: Path, outputs: str, keep: tuple[str, ...] = ()) -> dict:
    """`rfdnet COMMAND --out` run whole, and run again after a SIGKILL once its first file matching
    `outputs` appears (a pattern that leaves out the dot-named temporaries); -> the files compared
    (names in `keep` aside) and those whose bytes differ."""
    args = [sys.executable, "-m", "rfdnet.cli", *command, "--out"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([*args, str(folder / "whole")], check=True, capture_output=True, env=env)
    cut = folder / "cut"
    process = subprocess.Popen([*args, str(cut)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                               start_new_session=True)  # its worker processes die with it
    deadline = time.time() + 120
    while time.time() < deadline and process.poll() is None and not any(cut.glob(outputs)):
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    at_kill = len(list(cut.glob(outputs)))
    rerun = subprocess.run([*args, str(cut)], capture_output=True, env=env)
    whole, resumed = ({k: v for k, v in _digests(root).items() if Path(k).name not in keep}
                      for root in (folder / "whole", cut))
    return {"at_kill": at_kill, "rerun_exit": rerun.returncode, "files": len(whole),
            "differing": sorted(k for k in set(whole) | set(resumed) if whole.get(k) != resumed.get(k))}


def killed_synth(folder: Path) -> dict:
    """An uninterrupted `rfdnet synth` against one killed after its first scene and run again."""
    folder.mkdir()
    return _killed_and_run_again(["synth", "--scenes", "4", "--seed", "8", "--points", "4000", "--workers", "1"],
                                 folder, "scenes/[!.]*.npz")


def killed_import(folder: Path) -> dict:
    """The same for `rfdnet shapes import` of four procedural meshes, killed after its first shape."""
    meshes = folder / "meshes"
    meshes.mkdir(parents=True)
    rng = np.random.default_rng(5)
    for class_id in range(4):
        make_furniture(class_id, rng).mesh.export(meshes / f"shape{class_id}.ply")
    class_map = folder / "map.json"
    class_map.write_text('{"classes": {"*": "chair"}}')
    return _killed_and_run_again(["shapes", "import", "--source", "meshes", "--root", str(meshes), "--class-map",
                                  str(class_map)], folder, "shapes/[!.]*.ply", keep=("import_log.jsonl",))


def _resume_failures(resume: dict) -> int:
    return len(resume["differing"]) + int(resume["rerun_exit"] != 0) + int(resume["at_kill"] == 0)


def fuzz_readers(cases: int) -> dict:
    sys.path.insert(0, str(ROOT))  # tests.data.fuzz_cases
    import bench_readers

    result = bench_readers.fuzz(cases, seed=0, timeout=10.0, pythonpath=str(ROOT))
    return bench_readers.fuzz_figures(result)


def report(procedural: dict, written: dict, library: dict, missing: dict, resume: dict, resume_import: dict,
           readers: dict, command: str, seconds: float) -> str:
    def agree(rows: list[float]) -> str:
        a = np.asarray(rows)
        return (f"{len(a)} shapes, min {a.min():.4f}, mean {a.mean():.4f}, {int((a < AGREEMENT).sum())} below "
                f"{AGREEMENT:.1%}") if len(a) else "none"

    fails = procedural["failures"]
    lines = [
        "# Reliability: every shape watertight, every input answered, interrupted work resumed", "",
        f"`{command}`", "",
        f"{cpu_description()}, Python {platform.python_version()}; {seconds:.0f} s in all. Each check, its cases and "
        "its failures, as measured by this run; earlier code was not re-run here.", "",
        "| check | cases | failures | what a failure is |", "|---|---:|---:|---|",
        f"| procedural shapes watertight | {procedural['shapes']} | {len(fails['plain'])} | not watertight, "
        "inconsistent winding or volume <= 0 |",
        f"| the same shapes warped by `--randomize` | {procedural['shapes']} | {len(fails['warped'])} | as above |",
        f"| shape files `rfdnet synth --scenes 6 --points 20000` wrote (seeds "
        f"{', '.join(map(str, written['seeds']))}), read back | {written['shapes']} | {len(written['failures'])} | as above |",
        f"| CAD library shapes watertight | {library['shapes']} | {len(library['failures'])} | as above |",
        f"| occupancy labels, procedural (every {LABEL_EVERY}th) | {len(procedural['agreements'])} | "
        f"{int((np.asarray(procedural['agreements']) < AGREEMENT).sum())} | under {AGREEMENT:.1%} of the labels "
        f"more than {BAND * 100:g} cm from the surface match a ray-parity test of the mesh |",
        f"| occupancy labels, CAD library | {len(library['agreements'])} | "
        f"{int((np.asarray(library['agreements']) < AGREEMENT).sum())} | as above |",
        f"| a library without bathtubs, CAD only | 1 | {int(not missing['refused'] or missing['wrote_anything'])} | "
        "runs, or writes a file before refusing |",
        f"| the same library mixed with procedural | 1 | {int('bathtub' not in missing['fallback'])} | bathtubs "
        "not drawn procedurally or not recorded in meta.json |",
        f"| `rfdnet synth` killed after scene {resume['at_kill']} and re-run | {resume['files']} files | "
        f"{_resume_failures(resume)} | a file whose bytes differ from an uninterrupted run's, a failed re-run, "
        "or a run that finished before the kill |",
        f"| `rfdnet shapes import` killed after shape {resume_import['at_kill']} and re-run | "
        f"{resume_import['files']} files | {_resume_failures(resume_import)} "
        "| as above, its log of attempts aside |",
        f"| fuzzed reader cases | {readers['cases']:,} | {readers['failures']} | an exception other than "
        "InputError, or over 10 s |",
        "",
        "## Details", "",
        f"- Label agreement, procedural: {agree(procedural['agreements'])}; CAD: {agree(library['agreements'])}.",
        f"- Not watertight: procedural {', '.join(fails['plain'][:10]) or 'none'}; warped "
        f"{', '.join(fails['warped'][:10]) or 'none'}; written {', '.join(written['failures'][:10]) or 'none'}; "
        f"CAD {', '.join(library['failures'][:10]) or 'none'}.",
        f"- CAD only without bathtubs: {missing['message'] or 'no error'} (files written: "
        f"{'yes' if missing['wrote_anything'] else 'none'}); mixed: procedural stand-ins for "
        f"{', '.join(missing['fallback']) or 'nothing'}.",
        f"- Fuzzing: {readers['cases']:,} cases in {readers['seconds']:.0f} s ({readers['ms_per_case']} ms a case): "
        f"{readers['outcomes']['parsed']:,} parsed, {readers['outcomes']['InputError']:,} InputError, "
        f"{readers['outcomes']['other']} other, {readers['outcomes']['timeout']} timeouts; slowest case "
        f"{readers['slowest_case']['ms']} ms; worker RSS {readers['worker_rss_mib']['after_first_case']} → "
        f"{readers['worker_rss_mib']['peak']} MiB.",
        "- CAD meshes with holes, flipped, duplicated and unwelded faces against their true solids, per kind and "
        "size: [damaged_meshes.md](damaged_meshes.md) (`benchmarks/bench_damage.py`).",
        "- Other checks of issue 33 run in `make test`: training killed at random steps and resumed "
        "(tests/train/test_kill_resume.py), big and lying PLY headers (tests/data/test_io_fuzz.py), every "
        "writing command pointed at a user's file or folder (tests/api/test_outputs.py); "
        "`python benchmarks/bench_readers.py` measures the 10M-point scan's peak RSS.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lib", required=True, help="a CAD library of both BlendSwap catalogues")
    parser.add_argument("--shapes", type=int, default=2000)
    parser.add_argument("--cases", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if not Path(args.lib, "index.json").is_file():
        raise InputError(f"{args.lib}: not a shape library (no index.json)")
    start = time.perf_counter()
    procedural = survey_procedural(args.shapes, args.seed)
    print(f"procedural: {procedural['failures']}", flush=True)
    library = survey_library(args.lib)
    print(f"library: {library['failures']}", flush=True)
    with tempfile.TemporaryDirectory() as folder:
        written = survey_written(Path(folder))
        print(f"written: {written['shapes']} shapes, {written['failures']}", flush=True)
        missing = missing_classes(args.lib, Path(folder))
        resume = killed_synth(Path(folder) / "synth")
        resume_import = killed_import(Path(folder) / "import")
    print(f"missing: {missing}; resume: {resume}; import: {resume_import}", flush=True)
    readers = fuzz_readers(args.cases)
    command = "python " + " ".join(["benchmarks/bench_reliability.py", *sys.argv[1:]])
    page = report(procedural, written, library, missing, resume, resume_import, readers, command, time.perf_counter() - start)
    publish(page, args.out)


if __name__ == "__main__":
    run_script(main)
