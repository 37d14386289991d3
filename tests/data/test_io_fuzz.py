"""The readers' contract under damaged input: a parsed cloud or one InputError line naming the file,
never another exception, never an allocation of what a header claims.

A fixed sample of tests/data/fuzz_cases.py (benchmarks/bench_readers.py runs 20,000 of them) and
Hypothesis properties, derandomized so that every run checks the same examples: any bytes under
any reader's extension, truncations and bit flips of valid files, headers that claim 10^8 to 10^13
points, NaN / inf coordinates, exact round trips of valid clouds.
"""

import io
import tempfile
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rfdnet import read_points
from rfdnet.data.formats.binary import CHUNK_BYTES
from rfdnet.data.io import _READERS
from rfdnet.data.scannet.ply import read_ply as read_scannet_ply
from rfdnet.data.scene import load_scene
from rfdnet.errors import InputError
from tests.data.fuzz_cases import (
    KINDS, POINT_KINDS, case_rng, case_points, make_case, read_case, valid_file, write_case,
)

FUZZ_SEEDS = range(1, 41)  # per kind: 18 kinds x 40 cases, a few seconds
FIXED = settings(derandomize=True, database=None, deadline=None, print_blob=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# Formats whose every byte is accounted for by the header: a cut anywhere must be an InputError.
CUT_MEANS_ERROR = ("ply_le", "ply_be", "ply_mixed_lists", "npy", "npz", "npz_stored", "pcd_binary", "scene",
                   "scannet")
MAGICS = (b"", b"ply\nformat binary_little_endian 1.0\nelement vertex 4294967296\nproperty float x\n",
          b"ply\nformat ascii 1.0\n", b"\x93NUMPY\x01\x00", b"\x93NUMPY\x02\x00", b"PK\x03\x04", b"OFF\n",
          b"# .PCD v0.7\nFIELDS x y z\n", b"v 1 2 3\n")


def _assert_contract(kind: str, path: Path) -> str:
    outcome, detail = read_case(kind, path)
    assert outcome in ("parsed", "InputError"), f"{kind} {path.name}: {detail}"
    if outcome == "InputError":
        assert detail.startswith(str(path)), f"the message does not name the file: {detail}"
    return outcome


# --- the fixed sample of seeded mutations ------------------------------------------------------------

@pytest.mark.parametrize("kind", POINT_KINDS)
def test_valid_files_parse_to_their_points(tmp_path, kind):
    data, name, _ = make_case(kind, 0)
    points = read_points(write_case(tmp_path, name, data))
    assert points.dtype == np.float32
    np.testing.assert_array_equal(points, case_points(kind, 0))


def test_valid_scene_and_scannet_files_parse(tmp_path):
    scene = load_scene(write_case(tmp_path, KINDS["scene"], make_case("scene", 0)[0]))
    np.testing.assert_array_equal(scene.points, case_points("scene", 0))
    mesh = read_scannet_ply(write_case(tmp_path, KINDS["scannet"], make_case("scannet", 0)[0]))
    np.testing.assert_array_equal(np.stack([mesh.vertices[k] for k in "xyz"], axis=1), case_points("scannet", 0))
    assert _assert_contract("shape", write_case(tmp_path, KINDS["shape"], make_case("shape", 0)[0])) == "parsed"


@pytest.mark.parametrize("kind", list(KINDS))
def test_mutated_files_parse_or_raise_one_input_error(tmp_path, kind):
    outcomes = {_assert_contract(kind, write_case(tmp_path / str(seed), KINDS[kind], make_case(kind, seed)[0]))
                for seed in FUZZ_SEEDS}
    assert "InputError" in outcomes  # the mutations do reach the checks


# --- Hypothesis: damage of any kind ------------------------------------------------------------------

@settings(FIXED, max_examples=300)
@given(st.sampled_from(MAGICS), st.binary(max_size=2048), st.sampled_from(sorted(_READERS)))
def test_any_bytes_under_any_extension(magic, body, suffix):
    with tempfile.TemporaryDirectory() as tmp:
        path = write_case(Path(tmp), "scan" + suffix, magic + body)
        _assert_contract("ply_le", path)  # any point kind: read_points picks the reader by extension


@settings(FIXED, max_examples=150)
@given(st.sampled_from(CUT_MEANS_ERROR), st.integers(0, 200), st.floats(0, 1, exclude_max=True))
def test_a_cut_anywhere_is_an_input_error(kind, seed, where):
    data = valid_file(kind, case_rng(kind, seed))
    with tempfile.TemporaryDirectory() as tmp:
        path = write_case(Path(tmp), KINDS[kind], data[:int(where * len(data))])
        assert _assert_contract(kind, path) == "InputError"


@settings(FIXED, max_examples=200)
@given(st.sampled_from(list(KINDS)), st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 7)),
                                              min_size=1, max_size=8))
def test_bit_flips_parse_or_raise_one_input_error(kind, flips):
    data, name, _ = make_case(kind, 0)
    out = bytearray(data)
    for where, bit in flips:
        out[int(where * len(out))] ^= 1 << bit
    with tempfile.TemporaryDirectory() as tmp:
        _assert_contract(kind, write_case(Path(tmp), name, bytes(out)))


# --- headers that claim more than the file holds -----------------------------------------------------

def _claiming(fmt: str, count: int, points: np.ndarray) -> tuple[str, bytes]:
    """A file of `fmt` whose header claims `count` points over the data of `points` (fewer)."""
    if fmt in ("ply_binary", "ply_ascii"):
        kind = "binary_little_endian" if fmt == "ply_binary" else "ascii"
        head = (f"ply\nformat {kind} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\n"
                "property float z\nend_header\n").encode()
        body = points.astype("<f4").tobytes() if fmt == "ply_binary" else _rows(points)
        return "scan.ply", head + body
    if fmt in ("pcd_binary", "pcd_ascii"):
        mode = fmt.split("_")[1]
        head = (f"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {count}\nHEIGHT 1\nPOINTS {count}\n"
                f"DATA {mode}\n").encode()
        return "scan.pcd", head + (points.astype("<f4").tobytes() if mode == "binary" else _rows(points))
    if fmt == "off":
        return "scan.off", f"OFF\n{count} 0 0\n".encode() + _rows(points)
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f4", "fortran_order": False, "shape": (count, 3)})
    data = buffer.getvalue() + points.astype("<f4").tobytes()
    if fmt == "npy":
        return "scan.npy", data
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("points.npy", data)
    return "scan.npz", buffer.getvalue()


def _rows(points: np.ndarray) -> bytes:
    return "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in points.tolist()).encode()


@settings(FIXED, max_examples=60)
@given(st.sampled_from(("ply_binary", "ply_ascii", "pcd_binary", "pcd_ascii", "off", "npy", "npz")),
       st.integers(10**8, 10**13))
def test_a_huge_count_in_a_header_is_refused_without_allocating_it(fmt, count):
    points = np.random.default_rng(count % 1000).uniform(-2, 2, (200, 3)).astype(np.float32)
    name, data = _claiming(fmt, count, points)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_case(Path(tmp), name, data)
        tracemalloc.start()
        try:
            with pytest.raises(InputError, match="truncated") as raised:
                read_points(path)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert str(path) in str(raised.value) and "\n" not in str(raised.value)
    assert peak < 32 << 20, f"reading a header that claims {count} points allocated {peak >> 20} MiB"


# --- values ------------------------------------------------------------------------------------------

CLOUDS = st.integers(100, 400).flatmap(lambda n: arrays(
    np.float32, (n, 3), elements=st.floats(-40, 40, width=32, allow_nan=False, allow_infinity=False)))
BAD_VALUES = st.sampled_from([np.nan, np.inf, -np.inf])


def _write(fmt: str, path_stem: Path, points: np.ndarray) -> Path:
    """points: (N, 3) float32 written as `fmt` by trimesh, numpy or plain text, not by rfdnet."""
    if fmt == "ply":
        path = path_stem.with_suffix(".ply")
        trimesh.PointCloud(points).export(path)
    elif fmt in ("npy", "npz"):
        path = path_stem.with_suffix("." + fmt)
        np.save(path, points) if fmt == "npy" else np.savez_compressed(path, points=points)
    else:
        path = path_stem.with_suffix("." + fmt)
        sep = "," if fmt == "csv" else " "
        prefix = "v " if fmt == "obj" else ""
        lines = [prefix + sep.join(repr(v) for v in row) for row in points.tolist()]
        head = [f"OFF\n{len(points)} 0 0"] if fmt == "off" else []
        path.write_text("\n".join(head + lines) + "\n")
    return path


FORMATS = st.sampled_from(("ply", "npy", "npz", "xyz", "csv", "obj", "off"))


@settings(FIXED, max_examples=80)
@given(FORMATS, CLOUDS, st.sampled_from(("z", "y")))
def test_valid_clouds_come_back_exactly(fmt, points, up):
    with tempfile.TemporaryDirectory() as tmp:
        read = read_points(_write(fmt, Path(tmp) / "scan", points), up=up)
    expected = points if up == "z" else np.stack([points[:, 0], -points[:, 2], points[:, 1]], axis=1)
    np.testing.assert_array_equal(read, expected)


@settings(FIXED, max_examples=60)
@given(FORMATS, CLOUDS, st.data())
def test_nan_or_inf_coordinates_are_one_input_error(fmt, points, data):
    rows = data.draw(st.lists(st.integers(0, len(points) - 1), min_size=1, max_size=5, unique=True))
    points = points.copy()
    for row in rows:
        points[row, data.draw(st.integers(0, 2))] = data.draw(BAD_VALUES)
    with tempfile.TemporaryDirectory() as tmp:
        path = _write(fmt, Path(tmp) / "scan", points)
        with pytest.raises(InputError, match=f"{len(rows)} of {len(points)} points have NaN or infinite"):
            read_points(path)


# --- memory ------------------------------------------------------------------------------------------

def test_a_big_binary_ply_is_read_without_float64_copies(tmp_path):
    """ScanNet's vertex layout (float x, y, z, uchar r, g, b, a): reading holds the (N, 3) float32
    output and a chunk or two, not the file's bytes or a float64 table of every property."""
    n = 400_000
    vertex = np.zeros(n, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                          ("alpha", "u1")])
    rng = np.random.default_rng(1)
    for axis in "xyz":
        vertex[axis] = rng.uniform(-3, 3, n)
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex 400000\nproperty float x\nproperty float y\n"
            "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
            "end_header\n").encode()
    path = tmp_path / "big.ply"
    path.write_bytes(head + vertex.tobytes())
    tracemalloc.start()
    try:
        points = read_points(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(points, np.stack([vertex[k] for k in "xyz"], axis=1))
    limit = points.nbytes + CHUNK_BYTES + (1 << 20)  # a float64 output or the whole file read at once is over it
    assert peak < limit, f"peak {peak / 2**20:.1f} MiB, output {points.nbytes / 2**20:.1f} MiB"
