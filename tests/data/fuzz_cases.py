"""Valid files of every reader's format and seeded mutations of them.

Shared by the fuzz tests (tests/data/test_io_fuzz.py) and the reader benchmark
(benchmarks/bench_readers.py). A case is (kind, seed): `make_case` builds the same file bytes and
file name from it on every machine, and `read_case` runs the kind's reader on it. The readers'
contract: a case ends in a parsed result or one InputError, never another exception.
"""

from __future__ import annotations

import hashlib
import io
import re
from pathlib import Path
from typing import Callable

import numpy as np

from rfdnet.data.scannet.ply import read_ply
from rfdnet.data.scene import load_scene, load_shape
from rfdnet.errors import InputError

# kind -> the file name it is read under; "scene", "shape" and "scannet" go through those loaders.
KINDS = {
    "ply_ascii": "scan.ply", "ply_le": "scan.ply", "ply_be": "scan.ply", "ply_faces_first": "scan.ply",
    "ply_mixed_lists": "scan.ply", "obj": "scan.obj", "off": "scan.off", "npy": "scan.npy",
    "npz": "scan.npz", "npz_stored": "scan.npz", "xyz": "scan.xyz", "txt": "scan.txt", "csv": "scan.csv",
    "pcd_ascii": "scan.pcd", "pcd_binary": "scan.pcd", "scene": "scene.npz", "shape": "shapes/s0.npz",
    "scannet": "scene_vh_clean_2.ply",
}
POINT_KINDS = tuple(k for k in KINDS if k not in ("scene", "shape", "scannet"))

HUGE_NUMBERS = ("1000000000000", "100000000", "4294967295", "4294967296", "18446744073709551615",
                "99999999999999999999999999", "-1", "-4294967296", "0", "1e12", "3.5", "0x10", "")
BAD_WORDS = ("nan", "inf", "-inf", "1e400", "-1e400", "NaN", "1e38", "-0", "1_000", "0x1p3", "\x00", "é", "")


# --- valid files --------------------------------------------------------------------------------------

def _cloud(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = int(rng.integers(100, 260))
    return rng.uniform(-2, 2, (n, 3)).astype(np.float32), rng.integers(0, 256, (n, 3), dtype=np.uint8)


def _ply(fmt: str, points: np.ndarray, colors: np.ndarray, faces: list, faces_first: bool = False,
         count_type: str = "uchar") -> bytes:
    order = ">" if fmt == "binary_big_endian" else "<"
    vertex = np.zeros(len(points), [("x", order + "f4"), ("y", order + "f4"), ("z", order + "f4"),
                                    ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    vertex["x"], vertex["y"], vertex["z"] = points.T
    vertex["red"], vertex["green"], vertex["blue"] = colors.T
    vhead = [f"element vertex {len(points)}", "property float x", "property float y", "property float z",
             "property uchar red", "property uchar green", "property uchar blue"]
    fhead = [f"element face {len(faces)}", f"property list {count_type} int vertex_indices"]
    header = ["ply", f"format {fmt} 1.0", "comment fuzz base"] + (fhead + vhead if faces_first else vhead + fhead)
    head = ("\n".join(header + ["end_header"]) + "\n").encode()
    if fmt == "ascii":
        vlines = [" ".join(str(v) for v in row) for row in vertex.tolist()]
        flines = [" ".join(map(str, [len(f), *f])) for f in faces]
        return head + ("\n".join(flines + vlines if faces_first else vlines + flines) + "\n").encode()
    count = {"uchar": "u1", "int": "i4", "ushort": "u2"}[count_type]
    fbytes = b"".join(np.array([len(f)], order + count).tobytes() + np.array(f, order + "i4").tobytes() for f in faces)
    return head + (fbytes + vertex.tobytes() if faces_first else vertex.tobytes() + fbytes)


def _faces(rng: np.random.Generator, n: int, mixed: bool = False) -> list:
    sizes = rng.integers(3, 6, 30) if mixed else np.full(30, 3)
    return [rng.integers(0, n, int(s)).tolist() for s in sizes]


def _pcd(mode: str, points: np.ndarray, colors: np.ndarray) -> bytes:
    n = len(points)
    header = ["# .PCD v0.7", "VERSION 0.7", "FIELDS x y z _ intensity", "SIZE 4 4 4 1 2", "TYPE F F F U U",
              "COUNT 1 1 1 2 1", f"WIDTH {n}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}",
              f"DATA {mode}"]
    head = ("\n".join(header) + "\n").encode()
    if mode == "ascii":
        return head + "".join(f"{x!r} {y!r} {z!r} 0 0 {c}\n" for (x, y, z), c in
                              zip(points.tolist(), colors[:, 0].tolist())).encode()
    records = np.zeros(n, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("pad", "u1", (2,)), ("i", "<u2")])
    records["x"], records["y"], records["z"] = points.T
    records["i"] = colors[:, 0]
    return head + records.tobytes()


def _npz(compressed: bool, **arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return buffer.getvalue()


def _text_rows(points: np.ndarray, colors: np.ndarray, sep: str) -> str:
    return "".join(sep.join([repr(v) for v in p] + [str(c) for c in col]) + "\n"
                   for p, col in zip(points.tolist(), colors.tolist()))


def valid_file(kind: str, rng: np.random.Generator) -> bytes:
    """The bytes of a well-formed file of `kind`, drawn from `rng`, that its reader parses."""
    points, colors = _cloud(rng)
    n = len(points)
    if kind in ("ply_ascii", "ply_le", "ply_be"):
        fmt = {"ply_ascii": "ascii", "ply_le": "binary_little_endian", "ply_be": "binary_big_endian"}[kind]
        return _ply(fmt, points, colors, _faces(rng, n))
    if kind == "ply_faces_first":
        return _ply(str(rng.choice(["ascii", "binary_little_endian"])), points, colors, _faces(rng, n), True)
    if kind == "ply_mixed_lists":
        return _ply("binary_little_endian", points, colors, _faces(rng, n, mixed=True), bool(rng.integers(2)),
                    count_type=str(rng.choice(["uchar", "int", "ushort"])))
    if kind == "obj":
        text = "# fuzz\n" + "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in points.tolist())
        return (text + "vn 0 0 1\n" + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in _faces(rng, n))).encode()
    if kind == "off":
        faces = _faces(rng, n)
        text = f"OFF\n# fuzz\n{n} {len(faces)} 0\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in points.tolist())
        return (text + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)).encode()
    if kind == "npy":
        buffer = io.BytesIO()
        np.save(buffer, np.hstack([points, colors]).astype(str(rng.choice(["<f4", "<f8", ">f8"]))))
        return buffer.getvalue()
    if kind in ("npz", "npz_stored"):
        return _npz(kind == "npz", points=points, colors=colors)
    if kind in ("xyz", "txt", "csv"):
        sep = {"xyz": " ", "txt": "\t", "csv": ","}[kind]
        header = "x,y,z,r,g,b\n" if kind == "csv" else ""
        return (header + _text_rows(points, colors, sep)).encode()
    if kind in ("pcd_ascii", "pcd_binary"):
        return _pcd(kind.split("_")[1], points, colors)
    if kind == "scene":
        k = 2
        ids = rng.integers(-1, k, n)
        return _npz(bool(rng.integers(2)), points=points, instance_ids=ids.astype(np.int32),
                    semantic_ids=np.where(ids >= 0, 1, -1).astype(np.int32),
                    boxes=rng.uniform(0.2, 1.0, (k, 7)).astype(np.float32),
                    box_classes=np.array([1, 1], np.int32), shape_ids=np.array(["a", "b"]))
    if kind == "shape":
        queries = rng.uniform(-0.55, 0.55, (n, 3))
        return _npz(bool(rng.integers(2)), points=queries.astype(np.float16),
                    occupancies=np.all(np.abs(queries) < 0.4, axis=1), surface=points[:50] / 4)
    if kind == "scannet":
        return _ply("binary_little_endian", points, colors, _faces(rng, n))
    raise ValueError(f"unknown kind {kind!r}")


# --- mutations ----------------------------------------------------------------------------------------

def _header_end(data: bytes) -> int:
    """Where a text header of the file ends (PLY, PCD), else a few hundred bytes in."""
    for marker in (b"end_header\n", b"DATA ascii\n", b"DATA binary\n", b"}\n"):
        at = data.find(marker)
        if at >= 0:
            return at + len(marker)
    return min(len(data), 256)


def _replace_token(data: bytes, rng: np.random.Generator, pattern: bytes, choices: tuple[str, ...],
                   stop: int | None = None) -> bytes:
    """One match of `pattern` in data[:stop] replaced by one of `choices`."""
    matches = list(re.finditer(pattern, data[:stop] if stop else data))
    if not matches:
        return data
    m = matches[int(rng.integers(len(matches)))]
    return data[:m.start()] + str(rng.choice(choices)).encode() + data[m.end():]


def _nan_inf_binary(data: bytes, rng: np.random.Generator, start: int) -> bytes:
    """A few aligned 4-byte (or 8-byte) words past `start` set to a NaN or infinity."""
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        word = np.array([rng.choice([np.nan, np.inf, -np.inf, 3.4e38])], str(rng.choice(["<f4", ">f4", "<f8"])))
        at = start + 4 * int(rng.integers(0, max((len(data) - start) // 4 - 2, 1)))
        out[at:at + word.itemsize] = word.tobytes()
    return bytes(out[:len(data)])


def _zip_field(data: bytes, rng: np.random.Generator) -> bytes:
    """A size, count or offset field of a zip record set to a huge or zero value."""
    signatures = [m.start() for sig in (b"PK\x03\x04", b"PK\x01\x02", b"PK\x05\x06") for m in re.finditer(sig, data)]
    if not signatures:
        return data
    at = int(rng.choice(signatures)) + int(rng.choice([8, 10, 14, 18, 22, 24, 26, 28, 30, 42, 12, 16]))
    value = int(rng.choice([0, 1, 0xFFFF, 0xFFFFFFFF, 0x7FFFFFFF, len(data) * 1000]))
    out = bytearray(data)
    out[at:at + 4] = (value & 0xFFFFFFFF).to_bytes(4, "little")
    return bytes(out[:len(data)])


MUTATIONS = ("truncate", "bit_flips", "byte_set", "delete_range", "insert_junk", "duplicate_range",
             "header_number", "header_word", "value_word", "nan_inf", "zip_field", "empty", "foreign",
             "repeat_header", "crlf", "tail_junk")


def mutate(kind: str, data: bytes, rng: np.random.Generator, name: str) -> tuple[bytes, str]:
    """One mutation of `data`, a valid file of `kind`: -> (the bytes, what was done)."""
    n = len(data)
    op = str(rng.choice(MUTATIONS if n else ("foreign", "insert_junk", "tail_junk", "empty")))
    head = _header_end(data)
    if op == "truncate":
        cut = int(rng.choice([rng.integers(0, n), rng.integers(max(head - 20, 0), min(head + 40, n) + 1), n - 1]))
        return data[:cut], f"truncate at {cut} of {n}"
    if op == "bit_flips":
        out = bytearray(data)
        flips = int(rng.integers(1, 9))
        where = rng.integers(0, head if rng.random() < 0.5 else n, flips)
        for at in where:
            out[at] ^= 1 << int(rng.integers(8))
        return bytes(out), f"{flips} bit flips"
    if op == "byte_set":
        at = int(rng.integers(0, n))
        value = int(rng.choice([0, 0xFF, 0x7F, 0x80, 10, 32]))
        return data[:at] + bytes([value]) * int(rng.integers(1, 9)) + data[at + 8:], f"bytes at {at} set to {value}"
    if op == "delete_range":
        at, size = int(rng.integers(0, n)), int(rng.integers(1, 64))
        return data[:at] + data[at + size:], f"{size} bytes deleted at {at}"
    if op == "insert_junk":
        at = int(rng.integers(0, n + 1))
        junk = rng.integers(0, 256, int(rng.integers(1, 32)), dtype=np.uint8).tobytes()
        return data[:at] + junk + data[at:], f"{len(junk)} random bytes inserted at {at}"
    if op == "duplicate_range":
        at, size = int(rng.integers(0, n)), int(rng.integers(1, 200))
        return data[:at + size] + data[at:at + size] + data[at + size:], f"{size} bytes repeated at {at}"
    if op == "header_number":
        return _replace_token(data, rng, rb"-?\d+", HUGE_NUMBERS, head), "a header number replaced"
    if op == "header_word":
        words = ("ply", "format", "element", "property", "list", "end_header", "binary_big_endian", "ascii",
                 "double", "char", "FIELDS", "x", "OFF", "binary_compressed", "DATA", "SIZE 8", "TYPE I",
                 "COUNT 0", "'<f4'", "'|O'", "True", "(5, 5, 5)", "{", "v", "#")
        return _replace_token(data, rng, rb"[A-Za-z_']+|\(\d+, \d+\)", words, head), "a header word replaced"
    if op == "value_word":
        return _replace_token(data, rng, rb"-?\d+\.\d+(e-?\d+)?", BAD_WORDS), "a value replaced by a bad word"
    if op == "nan_inf":
        if kind in ("ply_ascii", "obj", "off", "xyz", "txt", "csv", "pcd_ascii") or (kind == "ply_faces_first"
                                                                                     and b"ascii" in data[:40]):
            return _replace_token(data, rng, rb"-?\d+\.\d+(e-?\d+)?", ("nan", "inf", "-inf", "1e400")), "nan/inf value"
        return _nan_inf_binary(data, rng, head), "nan/inf bytes"
    if op == "zip_field":
        return _zip_field(data, rng), "a zip size or offset field set to an extreme"
    if op == "empty":
        small = (b"\n", b" ", b"\x00", b"ply\n", b"PK\x05\x06")
        return b"" if rng.random() < 0.5 else bytes(rng.choice(list(small))), "empty"
    if op == "foreign":  # a valid file of another format under this kind's name
        other = str(rng.choice([k for k in KINDS if KINDS[k] != name]))
        return valid_file(other, rng), f"a valid {other} file"
    if op == "repeat_header":
        return data[:head] + data, "header repeated"
    if op == "crlf":
        return data.replace(b"\n", b"\r\n"), "CRLF line ends"
    if op == "tail_junk":
        return data + rng.integers(0, 256, int(rng.integers(1, 4096)), dtype=np.uint8).tobytes(), "junk appended"
    raise AssertionError(op)


def case_rng(kind: str, seed: int) -> np.random.Generator:
    """The generator case `seed` of `kind` draws its valid file and mutations from."""
    return np.random.default_rng([seed, list(KINDS).index(kind)])


def case_points(kind: str, seed: int) -> np.ndarray:
    """The (N, 3) float32 points of the valid file that case `seed` of `kind` starts from."""
    return _cloud(case_rng(kind, seed))[0]


def make_case(kind: str, seed: int) -> tuple[bytes, str, str]:
    """(file bytes, file name, description) of the fuzz case `seed` of `kind`; seed 0 is the valid file."""
    rng = case_rng(kind, seed)
    data = valid_file(kind, rng)
    if seed == 0:
        return data, KINDS[kind], "valid"
    rounds = 1 if rng.random() < 0.7 else int(rng.integers(2, 4))
    what = []
    for _ in range(rounds):
        data, done = mutate(kind, data, rng, KINDS[kind])
        what.append(done)
    return data, KINDS[kind], "; ".join(what)


# --- reading ------------------------------------------------------------------------------------------

def write_case(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def _check_points(points: object) -> None:
    if not (isinstance(points, np.ndarray) and points.ndim == 2 and points.shape[1] == 3
            and points.dtype == np.float32 and len(points) and np.isfinite(points).all()):
        raise AssertionError(f"read_points broke its contract: {type(points).__name__} "
                             f"{getattr(points, 'shape', '')} {getattr(points, 'dtype', '')}")


def reader_of(kind: str) -> Callable[[Path], object]:
    """The function that reads a case of `kind` from its path; it checks what comes back."""
    from rfdnet import read_points

    if kind == "scene":
        return load_scene
    if kind == "shape":
        return lambda path: load_shape(path.parents[1], path.stem)
    if kind == "scannet":
        return read_ply

    def points(path: Path) -> np.ndarray:
        result = read_points(path)
        _check_points(result)
        return result

    return points


def points_digest(result: object) -> str:
    """A digest of the points a reader returned: the array, or a scene's, shape's or mesh's points."""
    if hasattr(result, "vertices"):  # a ScanNet mesh
        result = np.stack([result.vertices[k] for k in "xyz"], axis=1)
    points = np.ascontiguousarray(getattr(result, "points", result))
    return hashlib.sha1(f"{points.dtype}{points.shape}".encode() + points.tobytes()).hexdigest()[:16]


def read_case(kind: str, path: Path) -> tuple[str, str]:
    """-> ("parsed" | "InputError" | "other", detail): the parsed points' digest, the message, or the
    exception. An InputError must be one line."""
    try:
        result = reader_of(kind)(path)
    except InputError as exc:
        message = str(exc)
        if "\n" in message or not message:
            return "other", f"InputError of {message.count(chr(10)) + 1} lines: {message[:200]!r}"
        return "InputError", message
    except Exception as exc:  # noqa: BLE001 -- any other exception breaks the contract
        return "other", f"{type(exc).__name__}: {str(exc)[:300]}"
    return "parsed", points_digest(result)

