"""Reading users' point clouds (every format, every bad input) and the output-folder checks."""

import os

import numpy as np
import pytest
import trimesh

from rfdnet.data.io import MIN_POINTS, read_point_table, read_points
from rfdnet.errors import InputError
from rfdnet.fileio import atomic_output_dir, check_output_dir

N = 300


@pytest.fixture
def cloud():
    """(N, 3) float32 points in a 4 m room and (N, 3) uint8 colours."""
    rng = np.random.default_rng(0)
    return rng.uniform(-2, 2, size=(N, 3)).astype(np.float32), rng.integers(0, 256, size=(N, 3), dtype=np.uint8)


# --- writers of test files, independent of the reader -----------------------------------------------

def _ply(path, fmt, points, colors=None, faces=None, faces_first=False):
    """A PLY file like ScanNet's: float x y z, uchar red green blue alpha, uchar/int face lists."""
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
    order = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "<"}[fmt]
    vertex = np.zeros(len(points), dtype=[(n, order + t) for n, t in fields])
    vertex["x"], vertex["y"], vertex["z"] = points.T
    if colors is not None:
        vertex["red"], vertex["green"], vertex["blue"] = colors.T
        vertex["alpha"] = 255
    names = {"f4": "float", "u1": "uchar"}
    vertex_header = [f"element vertex {len(points)}"] + [f"property {names[t]} {n}" for n, t in fields]
    face_header = [] if faces is None else [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    header = ["ply", f"format {fmt} 1.0", "comment written by test_io"]
    header += face_header + vertex_header if faces_first else vertex_header + face_header
    header.append("end_header")
    if fmt == "ascii":
        vlines = [" ".join(str(v) for v in row) for row in vertex.tolist()]
        flines = [] if faces is None else [" ".join(map(str, [len(f), *f])) for f in faces]
        body = "\n".join(flines + vlines if faces_first else vlines + flines) + "\n"
        data = body.encode()
    else:
        vbytes = vertex.tobytes()
        fbytes = b"" if faces is None else b"".join(
            np.array([len(f)], "u1").tobytes() + np.array(f, order + "i4").tobytes() for f in faces
        )
        data = fbytes + vbytes if faces_first else vbytes + fbytes
    path.write_bytes(("\n".join(header) + "\n").encode() + data)
    return path


def _pcd(path, mode, points, intensity):
    header = [
        "# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7", "FIELDS x y z intensity",
        "SIZE 4 4 4 2", "TYPE F F F U", "COUNT 1 1 1 1", f"WIDTH {len(points)}", "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(points)}", f"DATA {mode}",
    ]
    text = ("\n".join(header) + "\n").encode()
    if mode == "ascii":
        body = "".join(f"{x!r} {y!r} {z!r} {i}\n" for (x, y, z), i in zip(points.tolist(), intensity.tolist()))
        path.write_bytes(text + body.encode())
    else:
        records = np.zeros(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "<u2")])
        records["x"], records["y"], records["z"] = points.T
        records["i"] = intensity
        path.write_bytes(text + records.tobytes())
    return path


def _triangles(n, count=40):
    return np.random.default_rng(1).integers(0, n, size=(count, 3)).tolist()


# --- every format reads back the same points ----------------------------------------------------------

@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("with_faces", [False, True])
def test_ply_reads_back_points_and_colours(tmp_path, cloud, fmt, with_faces):
    points, colors = cloud
    path = _ply(tmp_path / "scan.ply", fmt, points, colors, _triangles(N) if with_faces else None)
    np.testing.assert_array_equal(read_points(path), points)
    table = read_point_table(path)
    assert table.shape == (N, 7)  # x y z red green blue alpha
    np.testing.assert_array_equal(table[:, 3:6], colors)
    assert np.all(table[:, 6] == 255)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_ply_with_faces_before_vertices_and_mixed_polygons(tmp_path, cloud, fmt):
    points, _ = cloud
    faces = _triangles(N) + [[0, 1, 2, 3], [4, 5, 6, 7, 8]]  # not all triangles: the slow walk
    path = _ply(tmp_path / "scan.ply", fmt, points, faces=faces, faces_first=True)
    np.testing.assert_array_equal(read_points(path), points)


def test_ply_written_by_trimesh(tmp_path, cloud):
    points, colors = cloud
    for encoding in ("ascii", "binary"):
        path = tmp_path / f"{encoding}.ply"
        path.write_bytes(trimesh.PointCloud(points, colors=colors).export(file_type="ply", encoding=encoding))
        np.testing.assert_allclose(read_points(path), points, atol=1e-6)


def test_obj_and_off(tmp_path, cloud):
    points, colors = cloud
    obj = "# test\nmtllib none.mtl\n" + "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in points.tolist())
    obj += "vn 0 0 1\nvt 0.5 0.5\n" + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in _triangles(N))
    (tmp_path / "scan.obj").write_text(obj)
    np.testing.assert_array_equal(read_points(tmp_path / "scan.obj"), points)

    off = f"OFF\n# comment\n{N} 40 0\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in points.tolist())
    off += "".join(f"3 {a} {b} {c}\n" for a, b, c in _triangles(N))
    (tmp_path / "scan.off").write_text(off)
    np.testing.assert_array_equal(read_points(tmp_path / "scan.off"), points)

    coff = f"COFF {N} 0 0\n" + "".join(
        f"{p[0]!r} {p[1]!r} {p[2]!r} {c[0]} {c[1]} {c[2]} 255\n" for p, c in zip(points.tolist(), colors.tolist())
    )
    (tmp_path / "colour.off").write_text(coff)
    np.testing.assert_array_equal(read_point_table(tmp_path / "colour.off")[:, 3:6], colors)
    np.testing.assert_array_equal(read_points(tmp_path / "colour.off"), points)


def test_npy_and_npz(tmp_path, cloud):
    points, colors = cloud
    np.save(tmp_path / "a.npy", np.hstack([points, colors]))
    np.testing.assert_array_equal(read_points(tmp_path / "a.npy"), points)
    np.savez(tmp_path / "keyed.npz", colors=colors, points=points)
    np.testing.assert_array_equal(read_points(tmp_path / "keyed.npz"), points)
    np.savez(tmp_path / "only.npz", scan=points.astype(np.float64))
    np.testing.assert_array_equal(read_points(tmp_path / "only.npz"), points)


@pytest.mark.parametrize("name, sep, header", [
    ("scan.xyz", " ", None), ("scan.txt", "\t", None), ("scan.csv", ",", "x,y,z,red,green,blue"),
    ("headed.txt", " ", "X Y Z R G B"),
])
def test_text_tables(tmp_path, cloud, name, sep, header):
    points, colors = cloud
    rows = [sep.join([repr(v) for v in p] + [str(c) for c in col]) for p, col in zip(points.tolist(), colors.tolist())]
    (tmp_path / name).write_text("\n".join(([header] if header else []) + rows) + "\n")
    np.testing.assert_array_equal(read_points(tmp_path / name), points)
    np.testing.assert_array_equal(read_point_table(tmp_path / name)[:, 3:], colors)


@pytest.mark.parametrize("mode", ["ascii", "binary"])
def test_pcd(tmp_path, cloud, mode):
    points, _ = cloud
    intensity = np.arange(N, dtype=np.uint16) * 7
    path = _pcd(tmp_path / "scan.pcd", mode, points, intensity)
    np.testing.assert_array_equal(read_points(path), points)
    np.testing.assert_array_equal(read_point_table(path)[:, 3], intensity)


def test_binary_pcd_with_padding_fields(tmp_path, cloud):
    points, _ = cloud  # PCL pads PointXYZRGB-like records with "_" fields of any count
    records = np.zeros(N, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("pad", "u1", (4,)), ("rgb", "<f4"),
                                 ("pad2", "u1", (12,))])
    records["x"], records["y"], records["z"] = points.T
    records["pad"], records["rgb"] = 99, 0.5
    header = (f"VERSION 0.7\nFIELDS x y z _ rgb _\nSIZE 4 4 4 1 4 1\nTYPE F F F U F U\nCOUNT 1 1 1 4 1 12\n"
              f"WIDTH {N}\nHEIGHT 1\nPOINTS {N}\nDATA binary\n")
    (tmp_path / "padded.pcd").write_bytes(header.encode() + records.tobytes())
    table = read_point_table(tmp_path / "padded.pcd")
    assert table.shape == (N, 4)
    np.testing.assert_array_equal(table[:, :3], points)
    assert np.all(table[:, 3] == 0.5)


def test_extra_columns_are_ignored_and_result_is_float32(tmp_path, cloud):
    points, _ = cloud
    np.save(tmp_path / "wide.npy", np.hstack([points, np.ones((N, 5))]))
    out = read_points(tmp_path / "wide.npy")
    assert out.shape == (N, 3) and out.dtype == np.float32


# --- axes and units -------------------------------------------------------------------------------------

def test_y_up_turns_to_z_up_right_handed(tmp_path, cloud):
    points, _ = cloud
    points = points.copy()
    points[0] = [1.0, 2.0, 3.0]
    np.save(tmp_path / "yup.npy", points)
    z_up = read_points(tmp_path / "yup.npy", up="y")
    np.testing.assert_array_equal(z_up[0], [1.0, -3.0, 2.0])
    np.testing.assert_array_equal(z_up, np.stack([points[:, 0], -points[:, 2], points[:, 1]], axis=1))
    # a proper rotation: x cross y = z is kept, so the scan is not mirrored
    ex, ey = z_up[1] - z_up[0], z_up[2] - z_up[0]
    px, py = points[1] - points[0], points[2] - points[0]
    assert np.dot(np.cross(ex, ey), z_up[3] - z_up[0]) == pytest.approx(
        np.dot(np.cross(px, py), points[3] - points[0]), rel=1e-4)


def test_scale_multiplies_and_millimetres_are_refused(tmp_path, cloud):
    points, _ = cloud
    np.save(tmp_path / "mm.npy", points * 1000.0)
    with pytest.raises(InputError, match=r"millimetres.*--scale 0\.001"):
        read_points(tmp_path / "mm.npy")
    np.testing.assert_allclose(read_points(tmp_path / "mm.npy", scale=0.001), points, rtol=1e-6)
    with pytest.raises(InputError, match=r"span \d+ m after scaling by 2.0; rfdnet expects an indoor scan"):
        read_points(tmp_path / "mm.npy", scale=2.0)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="scale must be a positive number"):
            read_points(tmp_path / "mm.npy", scale=bad)
    with pytest.raises(InputError, match="up axis must be 'z' or 'y'"):
        read_points(tmp_path / "mm.npy", up="x")


# --- bad input ------------------------------------------------------------------------------------------

def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_points(tmp_path / "nope.ply")
    (tmp_path / "scan.las").write_bytes(b"LASF")
    with pytest.raises(InputError, match=r"unknown point cloud format '\.las'; supported: .*\.ply.*\.pcd"):
        read_points(tmp_path / "scan.las")


@pytest.mark.parametrize("name", ["a.ply", "a.obj", "a.off", "a.npy", "a.npz", "a.xyz", "a.csv", "a.pcd"])
def test_empty_file(tmp_path, name):
    (tmp_path / name).write_bytes(b"")
    with pytest.raises(InputError, match="empty file"):
        read_points(tmp_path / name)


def test_header_only_and_no_vertex_files(tmp_path):
    (tmp_path / "h.csv").write_text("x,y,z\n")
    with pytest.raises(InputError, match="only a header line"):
        read_points(tmp_path / "h.csv")
    (tmp_path / "f.obj").write_text("# faces only\nf 1 2 3\n")
    with pytest.raises(InputError, match="no vertex"):
        read_points(tmp_path / "f.obj")
    (tmp_path / "x.ply").write_text("hello\n")
    with pytest.raises(InputError, match="not a PLY file"):
        read_points(tmp_path / "x.ply")


@pytest.mark.parametrize("fmt", ["binary_little_endian", "ascii"])
def test_truncated_ply(tmp_path, cloud, fmt):
    points, colors = cloud
    full = _ply(tmp_path / "full.ply", fmt, points, colors, _triangles(N)).read_bytes()
    header_end = full.index(b"end_header") + len(b"end_header\n")
    cut_in_vertices = full[: header_end + (len(full) - header_end) // 3]
    (tmp_path / "cut.ply").write_bytes(cut_in_vertices)
    with pytest.raises(InputError, match="truncated PLY"):
        read_points(tmp_path / "cut.ply")
    (tmp_path / "cut_faces.ply").write_bytes(full[:-20])
    with pytest.raises(InputError, match="truncated PLY"):
        read_points(tmp_path / "cut_faces.ply")
    (tmp_path / "cut_header.ply").write_bytes(full[:40])
    with pytest.raises(InputError, match="truncated PLY header"):
        read_points(tmp_path / "cut_header.ply")


def test_truncated_pcd_and_off(tmp_path, cloud):
    points, _ = cloud
    full = _pcd(tmp_path / "full.pcd", "binary", points, np.zeros(N, np.uint16)).read_bytes()
    (tmp_path / "cut.pcd").write_bytes(full[:-100])
    with pytest.raises(InputError, match="truncated PCD"):
        read_points(tmp_path / "cut.pcd")
    (tmp_path / "cut.off").write_text(f"OFF\n{N} 0 0\n" + "0 0 0\n" * 10)
    with pytest.raises(InputError, match=f"truncated OFF: the header promises {N} vertices, the file has 10"):
        read_points(tmp_path / "cut.off")


def test_binary_compressed_pcd_is_refused_clearly(tmp_path):
    (tmp_path / "c.pcd").write_bytes(
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 200\nHEIGHT 1\n"
        b"POINTS 200\nDATA binary_compressed\n\x10\x00\x00\x00"
    )
    with pytest.raises(InputError, match="binary_compressed PCD is not supported; save it as binary or ascii"):
        read_points(tmp_path / "c.pcd")


def test_too_few_points(tmp_path, cloud):
    points, _ = cloud
    for fmt in ("ascii", "binary_little_endian"):
        _ply(tmp_path / f"none_{fmt}.ply", fmt, points[:0])
        with pytest.raises(InputError, match="no points"):
            read_points(tmp_path / f"none_{fmt}.ply")
    np.save(tmp_path / "few.npy", points[: MIN_POINTS - 1])
    with pytest.raises(InputError, match=f"{MIN_POINTS - 1} points; rfdnet needs at least {MIN_POINTS}"):
        read_points(tmp_path / "few.npy")
    np.save(tmp_path / "enough.npy", points[:MIN_POINTS])
    assert len(read_points(tmp_path / "enough.npy")) == MIN_POINTS


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_and_inf_are_refused(tmp_path, cloud, bad):
    points, _ = cloud
    points = points.copy()
    points[[3, 7], 1] = bad
    np.save(tmp_path / "bad.npy", points)
    with pytest.raises(InputError, match=f"2 of {N} points have NaN or infinite coordinates"):
        read_points(tmp_path / "bad.npy")
    ascii_path = _pcd(tmp_path / "bad.pcd", "ascii", points, np.zeros(N, np.uint16))
    with pytest.raises(InputError, match="NaN or infinite"):
        read_points(ascii_path)


@pytest.mark.parametrize("columns", [1, 2])
def test_one_or_two_columns_are_refused(tmp_path, cloud, columns):
    points, _ = cloud
    np.savetxt(tmp_path / "thin.csv", points[:, :columns], delimiter=",")
    with pytest.raises(InputError, match=f"{columns} column\\(s\\) per point; need at least 3"):
        read_points(tmp_path / "thin.csv")
    np.save(tmp_path / "thin.npy", points[:, :columns])
    with pytest.raises(InputError, match="need at least 3"):
        read_points(tmp_path / "thin.npy")
    np.save(tmp_path / "flat.npy", points[:, 0])
    with pytest.raises(InputError, match=r"shape \(300,\)"):
        read_points(tmp_path / "flat.npy")


def test_malformed_rows_and_arrays(tmp_path, cloud):
    points, _ = cloud
    rows = [" ".join(repr(v) for v in p) for p in points.tolist()]
    rows[50] = "1.0 2.0"
    (tmp_path / "ragged.xyz").write_text("\n".join(rows))
    with pytest.raises(InputError, match="cannot read the rows as numbers"):
        read_points(tmp_path / "ragged.xyz")
    rows[50] = "1.0 abc 3.0"
    (tmp_path / "words.xyz").write_text("\n".join(rows))
    with pytest.raises(InputError, match="cannot read the rows as numbers"):
        read_points(tmp_path / "words.xyz")
    (tmp_path / "junk.npy").write_bytes(b"not an array at all")
    with pytest.raises(InputError, match="not a readable .npy array"):
        read_points(tmp_path / "junk.npy")
    np.savez(tmp_path / "two.npz", a=points, b=points)
    with pytest.raises(InputError, match="no 'points' array among a, b"):
        read_points(tmp_path / "two.npz")
    np.save(tmp_path / "text.npy", np.array([["a", "b", "c"]] * 200))
    with pytest.raises(InputError, match="expected numbers"):
        read_points(tmp_path / "text.npy")


def test_messages_are_one_line(tmp_path, cloud):
    points, _ = cloud
    np.save(tmp_path / "mm.npy", points * 1000)
    (tmp_path / "ragged.csv").write_text("1,2,3\n" * 150 + "1,2\n")
    for path in (tmp_path / "mm.npy", tmp_path / "ragged.csv", tmp_path / "missing.ply", tmp_path / "a.las"):
        with pytest.raises(InputError) as info:
            read_points(path)
        assert "\n" not in str(info.value)


# --- output folders -------------------------------------------------------------------------------------

def test_check_output_dir(tmp_path):
    fresh = tmp_path / "a" / "b" / "out"
    assert check_output_dir(fresh, force=False) == fresh
    assert not fresh.exists(), "checking must not create anything"
    (tmp_path / "empty").mkdir()
    check_output_dir(tmp_path / "empty", force=False)

    full = tmp_path / "full"
    full.mkdir()
    (full / "detections.json").write_text("{}")
    with pytest.raises(InputError, match="exists; pass --force to overwrite"):
        check_output_dir(full, force=False)
    assert check_output_dir(full, force=True) == full

    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="exists and is not a folder"):
        check_output_dir(tmp_path / "file", force=True)
    with pytest.raises(InputError, match="is a file"):
        check_output_dir(tmp_path / "file" / "out", force=False)
    assert not list(tmp_path.glob(".rfdnet-write-test*"))


def test_check_output_dir_refuses_the_working_folder(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    (work / "scan.ply").write_text("mine")
    monkeypatch.chdir(work)
    for target in (".", work, tmp_path):
        with pytest.raises(InputError, match="is the current folder or holds it"):
            check_output_dir(target, force=True)
    assert (work / "scan.ply").exists()
    assert check_output_dir("out", force=False) == work / "out"


def test_check_output_dir_unwritable(tmp_path):
    if os.geteuid() == 0:  # root writes through permission bits; a read-only file system still stops it
        target = "/proc/rfdnet-out"
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = locked / "out"
    with pytest.raises(InputError, match="cannot write to"):
        check_output_dir(target, force=False)


def _siblings(path):
    return sorted(p.name for p in path.parent.iterdir() if p.name != path.name)


def test_atomic_output_dir_success_and_failure(tmp_path):
    out = tmp_path / "out"
    with atomic_output_dir(out, force=False) as tmp:
        (tmp / "meshes").mkdir()
        (tmp / "meshes" / "00_chair.ply").write_text("ply")
        assert not out.exists(), "the folder appears only at the end"
    assert (out / "meshes" / "00_chair.ply").read_text() == "ply"
    assert _siblings(out) == []
    umask = os.umask(0o022)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask, "an ordinary folder's mode, not mkdtemp's 0700"

    with pytest.raises(InputError, match="exists; pass --force"):
        with atomic_output_dir(out, force=False):
            pass

    with pytest.raises(RuntimeError):
        with atomic_output_dir(out, force=True) as tmp:
            (tmp / "half.json").write_text("{")
            raise RuntimeError("crash while writing")
    assert sorted(p.name for p in out.iterdir()) == ["meshes"], "a failure keeps the old results"
    assert _siblings(out) == []

    with atomic_output_dir(out, force=True) as tmp:
        (tmp / "detections.json").write_text("{}")
    assert sorted(p.name for p in out.iterdir()) == ["detections.json"], "force replaces the old results"
    assert _siblings(out) == []

    fresh = tmp_path / "fresh"
    with pytest.raises(RuntimeError):
        with atomic_output_dir(fresh, force=False):
            raise RuntimeError("crash")
    assert not fresh.exists() and _siblings(out) == []


def test_only_atomic_temporaries_are_removed(tmp_path):
    """A killed write's temporary goes; a user's hidden files that merely look alike stay."""
    import os

    from rfdnet.fileio import atomic_path, remove_temporaries

    with pytest.raises(KeyboardInterrupt):
        with atomic_path(tmp_path / "scene.npz") as tmp:
            tmp.write_bytes(b"half")
            left = tmp.with_name(tmp.name + ".kept")
            os.link(tmp, left)  # what a SIGKILL leaves: the temporary, under atomic_path's name
            raise KeyboardInterrupt
    left.rename(tmp)
    mine = [".notes.tmp.txt", ".scene.tmp.npz", ".backup.tmp", ".x.TOOLONG12.tmp.npz"]
    for name in mine:
        (tmp_path / name).write_text("the user's")
    assert remove_temporaries(tmp_path) == [tmp]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(mine)
