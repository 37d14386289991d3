"""benchmarks/bench_readers.py end to end on a few cases: every case is counted under its reader kind,
the valid files parse, and no case breaks the readers' contract."""

import json
import subprocess
import sys
from pathlib import Path

from tests.data.fuzz_cases import KINDS

ROOT = Path(__file__).resolve().parents[2]


def test_bench_readers_counts_every_case_and_writes_json(tmp_path):
    cases = 3 * len(KINDS)  # seeds 0 (the valid file), 1 and 2 of every kind
    out = tmp_path / "readers.json"
    result = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_readers.py"), "--cases", str(cases),
                             "--big-points", "0", "--json", str(out)], capture_output=True, text=True, cwd=tmp_path,
                            timeout=600)
    assert result.returncode == 0, result.stderr
    fuzz = json.loads(out.read_text())["fuzz"]["after"]
    assert fuzz["cases"] == cases == sum(fuzz["outcomes"].values())
    assert set(fuzz["outcomes_by_kind"]) == set(KINDS)
    assert all(counts["parsed"] >= 1 for counts in fuzz["outcomes_by_kind"].values())
    assert fuzz["failures"] == 0, fuzz["broke_contract"]
