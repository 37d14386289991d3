"""The benchmark and tool scripts answer bad input as the rfdnet commands do: one line, exit code 2."""

import subprocess
import sys
from pathlib import Path

import pytest

from rfdnet.errors import InputError, run_script

ROOT = Path(__file__).resolve().parents[2]


def test_run_script_turns_an_input_error_into_one_line_and_exit_2(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["tool.py"])

    def main():
        raise InputError("data/x: no such folder")

    with pytest.raises(SystemExit) as exit_info:
        run_script(main)
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "tool.py: error: data/x: no such folder\n"


def test_run_script_lets_other_errors_through():
    def main():
        raise RuntimeError("a bug, not bad input")

    with pytest.raises(RuntimeError):
        run_script(main)


# The choose_*.py tools are `rfdnet tune` now: tests/api/test_tune.py.
@pytest.mark.parametrize("script, args", [
    ("tools/eval_model.py", ["--weights", "missing.safetensors", "--data", "nowhere", "--out-prefix", "x"]),
    ("tools/decoder_capacity.py", ["--data", "nowhere", "--runs", "partial"]),
    ("benchmarks/bench_shape_step.py", ["--data", "nowhere"]),
    # flags argparse itself refuses: one line too, not its usage block
    ("tools/eval_model.py", ["--weights", "w", "--data", "d", "--out-prefix", "x", "--mise-start", "48"]),
    ("tools/eval_model.py", ["--weights", "w", "--data", "d", "--out-prefix", "x", "--precision", "fp99"]),
    ("benchmarks/bench_mesh.py", ["--data", "d"]),
    ("benchmarks/bench_readers.py", ["--cases", "0"]),
    ("benchmarks/bench_uncertainty.py", ["--data", "nowhere"]),
    ("benchmarks/bench_labels.py", ["--catalogs", "missing.sh3f"]),
    ("benchmarks/bench_uncertainty.py", ["--data", "d", "--samples", "1"]),
])
def test_a_benchmark_given_a_missing_file_or_a_bad_flag_prints_one_line(script, args, tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / script), *args], capture_output=True, text=True,
                            cwd=tmp_path)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().count("\n") == 0 and result.stderr.startswith(f"{Path(script).name}: error: ")
