"""Reliability of the file readers: seeded mutations of valid files of every format, and big scans.

Usage: .venv/bin/python benchmarks/bench_readers.py [--cases 20000] [--seed 0] [--timeout 10]
       [--big-points 10000000] [--before-commit COMMIT] [--json runs/bench_readers.json]

Fuzz: `--cases` cases of tests/data/fuzz_cases.py (every reader kind in turn: PLY ascii / binary
LE / BE with list elements, OBJ, OFF, NPY, NPZ, XYZ / TXT / CSV, PCD ascii / binary, the scene and
shape npz loaders and the ScanNet PLY mesh reader), each a valid file with one to three seeded
mutations (truncations, bit flips, header numbers set to 10^12 and the like, NaN / inf, empty
files, a valid file of another format under the name ...). They run one after another in a worker
process capped at 2 GiB of address space beyond its start; a case that takes longer than
`--timeout` seconds is a timeout, and the worker is restarted. Each case ends as parsed, InputError
(one line), other exception (a bug) or timeout (a bug).

Big: a `--big-points` binary PLY (x, y, z float, red green blue alpha uchar, ScanNet's vertex
layout) and the same scan as ascii PLY through `rfdnet infer --resolution 32`, and a binary PLY
whose header claims 100M points over a short body; peak RSS of each run. With `--before-commit`,
the same runs and the fuzz cases also go through the package as it was at that commit (`git
archive`), for the before / after figures.

The figures go to runs/bench_readers.json (git-ignored; --json elsewhere): outcomes per reader
kind, failures (other exceptions and timeouts), time, the worker's RSS; per big scan the exit
code, peak RSS and stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.fileio import write_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "runs" / "bench_readers.json"
RSS_LIMIT_MIB = 2384  # issue #33: a 10M-point scan through `rfdnet infer` within 2.5 GB (2.5e9 bytes)
CLAIMED_POINTS = 100_000_000
ADDRESS_SPACE_MARGIN = 2 << 30  # bytes a worker may map beyond what it holds after its imports

# Runs a command, then prints its peak RSS in KiB: the largest child of this process is that command.
RSS_WRAPPER = ("import resource, subprocess, sys; code = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, "
               "stderr=subprocess.PIPE, text=True); sys.stderr.write(code.stderr); "
               "print(code.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or platform.machine()


# --- the worker: reads cases, one a line on stdin, answers one JSON line each ------------------------

def worker() -> None:
    sys.path.append(str(ROOT))  # for tests.data.fuzz_cases; rfdnet comes first from PYTHONPATH (this tree or a "before")
    import rfdnet

    if not hasattr(rfdnet, "read_points"):  # the package before read_points was exported
        from rfdnet.data.io import read_points

        rfdnet.read_points = read_points
    from tests.data.fuzz_cases import make_case, read_case, write_case

    with open("/proc/self/status") as status:
        size = next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmSize"))
    resource.setrlimit(resource.RLIMIT_AS, (size + ADDRESS_SPACE_MARGIN, size + ADDRESS_SPACE_MARGIN))
    folder = Path(tempfile.mkdtemp(prefix="bench-readers-"))
    try:
        for line in sys.stdin:
            kind, seed = line.split()
            data, name, what = make_case(kind, int(seed))
            case = folder / "case"
            shutil.rmtree(case, ignore_errors=True)
            path = write_case(case, name, data)
            start = time.perf_counter()
            outcome, detail = read_case(kind, path)
            seconds = time.perf_counter() - start
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            print(json.dumps({"outcome": outcome, "detail": detail, "seconds": seconds, "rss_kib": rss,
                              "what": what, "bytes": len(data)}), flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class Worker:
    def __init__(self, pythonpath: str) -> None:
        env = {**os.environ, "PYTHONPATH": pythonpath, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
                                     bufsize=1)

    def run(self, kind: str, seed: int, timeout: float) -> dict:
        """The worker's answer for a case; a case with no answer in time is a timeout, a dead worker an
        other exception (the caller starts a new worker after either)."""
        self.proc.stdin.write(f"{kind} {seed}\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout + 30)  # + building and writing the case
        if not ready:
            return {"outcome": "timeout", "detail": f"no answer in {timeout + 30:g} s", "seconds": float("inf")}
        line = self.proc.stdout.readline()
        if not line:
            return {"outcome": "other", "detail": f"the worker died (exit {self.proc.wait()})", "seconds": 0.0}
        result = json.loads(line)
        if result["seconds"] > timeout:
            result["outcome"] = "timeout"
        return result

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait()


def fuzz(cases: int, seed: int, timeout: float, pythonpath: str) -> dict:
    from tests.data.fuzz_cases import KINDS, make_case

    kinds = list(KINDS)
    counts: dict[str, Counter] = defaultdict(Counter)
    others, messages = [], Counter()
    worst_time = {"seconds": 0.0}
    worst_rss = {"growth_kib": -1}
    start = time.perf_counter()
    worker_ = Worker(pythonpath)
    base_rss = None
    digests = {}
    for i in range(cases):
        kind = kinds[i % len(kinds)]
        case_seed = seed * 1_000_003 + i // len(kinds)
        result = worker_.run(kind, case_seed, timeout)
        if "rss_kib" not in result:  # no answer: a new worker for the next case
            worker_.stop()
            worker_ = Worker(pythonpath)
            result.update(rss_kib=0, what=make_case(kind, case_seed)[2])
        counts[kind][result["outcome"]] += 1
        if result["outcome"] == "parsed":
            digests[kind, case_seed] = result["detail"]
        if result["outcome"] in ("other", "timeout"):
            others.append((kind, case_seed, result["what"], result["detail"]))
        elif result["outcome"] == "InputError":
            messages[_message_shape(result["detail"])] += 1
        if result["seconds"] > worst_time["seconds"]:
            worst_time = {**result, "kind": kind, "seed": case_seed}
        if result["rss_kib"]:
            if base_rss is None:
                base_rss = result["rss_kib"]
            if result["rss_kib"] - base_rss > worst_rss["growth_kib"]:
                worst_rss = {**result, "kind": kind, "seed": case_seed, "growth_kib": result["rss_kib"] - base_rss}
        if (i + 1) % 2000 == 0:
            print(f"  {i + 1} cases, {time.perf_counter() - start:.0f} s", file=sys.stderr)
    worker_.stop()
    return {"cases": cases, "seconds": time.perf_counter() - start, "counts": counts, "others": others,
            "digests": digests,
            "messages": messages, "worst_time": worst_time, "worst_rss": worst_rss, "base_rss_kib": base_rss or 0}


def _message_shape(message: str) -> str:
    """An InputError message without its path and numbers, to count kinds of message."""
    text = message.split(": ", 1)[1] if ": " in message else message
    return " ".join("N" if any(c.isdigit() for c in w) else w for w in text.split())[:90]


# --- big scans ----------------------------------------------------------------------------------------

PLY_VERTEX = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
              ("alpha", "u1")]


def _ply_header(fmt: str, count: int) -> bytes:
    return (f"ply\nformat {fmt} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\n"
            "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
            "property uchar alpha\nend_header\n").encode()


def write_big_scans(folder: Path, count: int) -> dict[str, Path]:
    """A room of `count` points as binary and ascii PLY, and a 100M-point header over a short body."""
    rng = np.random.default_rng(0)
    binary, ascii_, claim = folder / "big_binary.ply", folder / "big_ascii.ply", folder / "claims_100m.ply"
    with open(binary, "wb") as fb, open(ascii_, "wb") as fa:
        fb.write(_ply_header("binary_little_endian", count))
        fa.write(_ply_header("ascii", count))
        for lo in range(0, count, 1_000_000):
            n = min(1_000_000, count - lo)
            v = np.zeros(n, PLY_VERTEX)
            v["x"], v["y"] = rng.uniform(-3, 3, n), rng.uniform(-2.5, 2.5, n)
            v["z"] = rng.uniform(0, 1.6, n) ** 2  # denser near the floor, as scans are
            v["red"], v["green"], v["blue"] = rng.integers(0, 256, (3, n))
            v["alpha"] = 255
            fb.write(v.tobytes())
            columns = [np.char.mod("%.6g", v[k].astype(np.float64)) for k in "xyz"]
            columns += [v[k].astype(str) for k in ("red", "green", "blue", "alpha")]
            rows = columns[0]
            for c in columns[1:]:
                rows = np.char.add(np.char.add(rows, " "), c)
            fa.write(("\n".join(rows.tolist()) + "\n").encode())
    claim.write_bytes(_ply_header("binary_little_endian", CLAIMED_POINTS) + np.zeros(1000, PLY_VERTEX).tobytes())
    return {"binary": binary, "ascii": ascii_, "claims_100m": claim}


def infer_rss(scan: Path, out: Path, pythonpath: str) -> dict:
    """Peak RSS and wall time of `rfdnet infer SCAN --resolution 32`, and its exit code and stderr."""
    shutil.rmtree(out, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": pythonpath}
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-c", RSS_WRAPPER, sys.executable, "-m", "rfdnet.cli", "infer", str(scan),
                          "--out", str(out), "--resolution", "32"], capture_output=True, text=True, env=env,
                         cwd=out.parent)  # not this tree: `-m` puts the working folder first on sys.path
    code, rss = run.stdout.split()
    shutil.rmtree(out, ignore_errors=True)
    return {"code": int(code), "rss_mib": int(rss) / 1024, "seconds": time.perf_counter() - start,
            "stderr": run.stderr.strip()}


# --- figures ------------------------------------------------------------------------------------------

OUTCOMES = ("parsed", "InputError", "other", "timeout")


def fuzz_figures(result: dict) -> dict:
    """The JSON figures of one fuzz run: outcomes per reader kind and in all, the cases that broke the
    contract (the first 40), the slowest case and the largest RSS growth."""
    totals = Counter()
    for counts in result["counts"].values():
        totals.update(counts)
    worst, heavy = result["worst_time"], result["worst_rss"]
    return {
        "cases": result["cases"],
        "seconds": round(result["seconds"], 1),
        "ms_per_case": round(1000 * result["seconds"] / result["cases"], 2),
        "failures": totals["other"] + totals["timeout"],
        "outcomes": {name: totals[name] for name in OUTCOMES},
        "outcomes_by_kind": {kind: {name: counts[name] for name in OUTCOMES} for kind, counts in result["counts"].items()},
        "broke_contract": [{"kind": k, "seed": s, "mutation": w, "error": d} for k, s, w, d in result["others"][:40]],
        "slowest_case": {"ms": round(1000 * worst["seconds"], 1), "kind": worst.get("kind"), "seed": worst.get("seed"),
                         "mutation": worst.get("what"), "outcome": worst.get("outcome")},
        "worker_rss_mib": {"after_first_case": round(result["base_rss_kib"] / 1024, 1),
                           "peak": round(max(heavy.get("rss_kib", 0), result["base_rss_kib"]) / 1024, 1)},
        "largest_rss_growth": {"mib": round(max(heavy["growth_kib"], 0) / 1024, 1), "kind": heavy.get("kind"),
                               "seed": heavy.get("seed"), "mutation": heavy.get("what")},
        "frequent_messages": [{"count": n, "message": m} for m, n in result["messages"].most_common(12)],
    }


def same_points(before: dict, after: dict) -> dict:
    """Of the cases both packages parsed, how many gave the very same points (the readers must not
    change what a valid file reads as); the first 20 that differ."""
    both = sorted(set(before["digests"]) & set(after["digests"]))
    differ = [{"kind": k, "seed": s} for k, s in both if before["digests"][k, s] != after["digests"][k, s]]
    return {"cases": len(both), "same_points": len(both) - len(differ), "differ": differ[:20],
            "parsed_before_only": [{"kind": k, "seed": s} for k, s in sorted(set(before["digests"]) - set(after["digests"]))][:20],
            "parsed_after_only": len(set(after["digests"]) - set(before["digests"]))}


def big_figures(run: dict) -> dict:
    """One big-scan run of `rfdnet infer`, and whether it kept its contract: exit 0 within
    RSS_LIMIT_MIB, or exit 2 with one line and no traceback."""
    lines = run["stderr"].splitlines()
    ok = (run["code"] == 0 and run["rss_mib"] <= RSS_LIMIT_MIB) or (
        run["code"] == 2 and len(lines) == 1 and "Traceback" not in run["stderr"])
    return {"exit_code": run["code"], "peak_rss_mib": round(run["rss_mib"]), "seconds": round(run["seconds"], 1),
            "stderr_lines": len(lines), "stderr_last_line": lines[-1] if lines else "", "ok": ok}


def main() -> None:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds a case may take")
    parser.add_argument("--big-points", type=int, default=10_000_000, help="points of the big scans (0: skip them)")
    parser.add_argument("--before-commit", default=None, help="also run everything on the package at this commit")
    parser.add_argument("--json", type=Path, default=RESULTS, help="where the figures go")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker()
    if args.cases < 1:
        raise InputError(f"--cases must be at least 1, got {args.cases}")
    sys.path.insert(0, str(ROOT))
    figures = {
        "command": " ".join(["python", "benchmarks/bench_readers.py", *sys.argv[1:]]),
        "machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__},
        "fuzz": {"seed": args.seed, "timeout_s": args.timeout,
                 "address_space_margin_gib": ADDRESS_SPACE_MARGIN >> 30},
    }
    with tempfile.TemporaryDirectory(prefix="bench-readers-") as tmp:
        tmp = Path(tmp)
        paths = {"after": str(ROOT)}
        if args.before_commit:
            before_tree = tmp / "before"
            before_tree.mkdir()
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.before_commit, "rfdnet"],
                                     capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", str(before_tree)], input=archive, check=True)
            paths["before"] = str(before_tree)
            figures["before_commit"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short",
                                                       args.before_commit], capture_output=True, text=True,
                                                      check=True).stdout.strip()
        runs = {}
        for when, pythonpath in paths.items():
            print(f"fuzz, {when} ({package_file(pythonpath)}): {args.cases} cases", file=sys.stderr)
            runs[when] = fuzz(args.cases, args.seed, args.timeout, pythonpath)
            figures["fuzz"][when] = fuzz_figures(runs[when])
            print(f"  {figures['fuzz'][when]['outcomes']}", file=sys.stderr)
        if "before" in runs:
            figures["fuzz"]["parsed_before_and_after"] = same_points(runs["before"], runs["after"])
        if args.big_points:
            print(f"writing {args.big_points:,}-point scans", file=sys.stderr)
            scans = write_big_scans(tmp, args.big_points)
            figures["big"] = {"points": args.big_points, "claimed_points": CLAIMED_POINTS,
                              "rss_limit_mib": RSS_LIMIT_MIB, "command": "rfdnet infer SCAN --out OUT --resolution 32",
                              "file_mib": {name: round(p.stat().st_size / 2**20) for name, p in scans.items()}}
            for when, pythonpath in paths.items():
                figures["big"][when] = {}
                for name, scan in scans.items():
                    run = big_figures(infer_rss(scan, tmp / "out", pythonpath))
                    figures["big"][when][name] = run
                    print(f"  {when} {name}: {run}", file=sys.stderr)
    write_text(args.json, json.dumps(figures, indent=2) + "\n")
    print(f"wrote {args.json}", file=sys.stderr)


def package_file(pythonpath: str) -> str:
    """The rfdnet package a process with PYTHONPATH `pythonpath` imports: the tree named, not the install."""
    env = {**os.environ, "PYTHONPATH": pythonpath}
    found = subprocess.run([sys.executable, "-c", "import rfdnet; print(rfdnet.__file__)"], capture_output=True,
                           text=True, env=env, check=True, cwd=tempfile.gettempdir()).stdout.strip()
    if not found.startswith(pythonpath):
        raise RuntimeError(f"PYTHONPATH={pythonpath} imports {found}")
    return found


if __name__ == "__main__":
    run_script(main)
