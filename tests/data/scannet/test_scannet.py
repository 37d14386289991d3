"""ScanNet v2 + Scan2CAD + ShapeNet conversion, on fixtures written here in the real file formats."""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rfdnet.classes import CLASS_IDS
from rfdnet.cli import main
from rfdnet.data.scannet.convert import (
    ModelShape, ScanFiles, ScanNetConfig, convert_scene, match_instances, prepare_scannet, read_axis_alignment,
    read_instances, split_lists,
)
from rfdnet.data.scannet.ply import read_ply
from rfdnet.data.scannet.scan2cad import SYNSET_CLASSES, cad_box, cad_frame, load_annotations, trs_matrix
from rfdnet.data.shapes.library import ImportConfig
from rfdnet.data.shapes.shapenet import MODEL_AXES
from rfdnet.data.shapes.watertight import WatertightConfig
from rfdnet.data.scene import load_scene, load_shape_mesh, read_meta, read_split, scene_path
from rfdnet.errors import InputError
from rfdnet.geometry.transforms import canonical_to_scene, rotz

# ShapeNetCore v2 model_normalized: up +Y, front -Z (shapenet.org), so left = up x front = -X.
SHAPENET_AXES = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
CHAIR, TABLE, DISPLAY, LAMP = "03001627", "04379243", "03211117", "03636649"


# ---------------------------------------------------------------------------------- fixture writers

def write_ply(path, points, faces, colors=None):
    """ScanNet's layout: binary little endian, x y z float, red green blue alpha uchar, uchar/int faces."""
    n, f = len(points), len(faces)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment VCGLIB generated\n"
        f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
        f"element face {f}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    vertex = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")])
    vertex["x"], vertex["y"], vertex["z"] = np.asarray(points, dtype=np.float32).T
    colors = np.full((n, 3), 128, np.uint8) if colors is None else colors
    vertex["red"], vertex["green"], vertex["blue"] = colors.T
    vertex["alpha"] = 255
    face = np.zeros(f, dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face["n"], face["idx"] = 3, faces
    path.write_bytes(header.encode("ascii") + vertex.tobytes() + face.tobytes())


def write_obj(path, mesh):
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def trs_dict(matrix):
    """Scan2CAD trs of a (4, 4) T @ R @ S matrix."""
    linear = matrix[:3, :3]
    scale = np.linalg.norm(linear, axis=0)
    q = Rotation.from_matrix(linear / scale).as_quat(scalar_first=True)
    return {"translation": matrix[:3, 3].tolist(), "rotation": q.tolist(), "scale": scale.tolist()}


def box_mesh(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def chair_model():
    """Y-up, front -Z: a seat and a backrest at +Z (the back). AABB x +-0.25, y -0.1..0.45, z +-0.22."""
    seat = box_mesh([-0.25, -0.1, -0.22], [0.25, 0.05, 0.22])
    back = box_mesh([-0.25, 0.05, 0.16], [0.25, 0.45, 0.22])
    return trimesh.util.concatenate([seat, back])


def table_model():
    """A top and a pedestal shifted towards the back. AABB x +-0.4, y +-0.3, z +-0.25."""
    top = box_mesh([-0.4, 0.2, -0.25], [0.4, 0.3, 0.25])
    leg = box_mesh([-0.05, -0.3, 0.0], [0.05, 0.2, 0.2])
    return trimesh.util.concatenate([top, leg])


def display_model():
    screen = box_mesh([-0.3, 0.0, -0.02], [0.3, 0.35, 0.03])
    foot = box_mesh([-0.1, -0.05, -0.08], [0.1, 0.0, 0.08])
    return trimesh.util.concatenate([screen, foot])


def placement(model_mesh, box):
    """(4, 4) model -> scene matrix T @ R @ S that puts the model's frame exactly on `box`."""
    frame = cad_frame(model_mesh.vertices, SHAPENET_AXES)
    linear = rotz(box[6]) @ np.diag(np.asarray(box[3:6]) / frame.lengths) @ SHAPENET_AXES
    matrix = np.eye(4)
    matrix[:3, :3] = linear
    matrix[:3, 3] = np.asarray(box[:3]) - linear @ frame.center
    return matrix


def axis_alignment(angle_deg, shift):
    matrix = np.eye(4)
    matrix[:3, :3] = rotz(np.radians(angle_deg))
    matrix[:3, 3] = shift
    return matrix


# Boxes in the axis-aligned scene frame: [cx, cy, cz, dx, dy, dz, heading].
CHAIR_BOX = np.array([1.0, 2.0, 0.45, 0.5, 0.6, 0.9, np.radians(30.0)])
TABLE_BOX = np.array([2.5, 1.0, 0.375, 0.8, 1.4, 0.75, np.radians(-100.0)])
DISPLAY_BOX = np.array([3.5, 3.2, 1.0, 0.2, 0.6, 0.45, np.radians(170.0)])  # no ScanNet instance
LAMP_BOX = np.array([0.5, 0.5, 0.6, 0.3, 0.3, 1.2, 0.0])


def object_scan(box, shrink=0.92):
    """A scanned object: a box mesh a bit inside its CAD box (partial scans fall short)."""
    mesh = trimesh.creation.box(extents=np.asarray(box[3:6]) * shrink).subdivide().subdivide()
    vertices = canonical_to_scene(mesh.vertices / box[3:6], box)
    return vertices, mesh.faces


def write_scene(scans, scene_id, align, rng):
    """A ScanNet scan folder: floor, wall, chair, table, lamp; `models` is what Scan2CAD aligns."""
    parts = {
        "floor": (box_mesh([0, 0, -0.02], [4, 4, 0]).subdivide().subdivide(), None),
        "wall": (box_mesh([0, 3.9, 0], [4, 4, 2.5]).subdivide().subdivide(), None),
        "chair": object_scan(CHAIR_BOX),
        "table": object_scan(TABLE_BOX),
        "lamp": object_scan(LAMP_BOX),
    }
    vertices, faces, segs, groups = [], [], [], []
    for object_id, (label, part) in enumerate(parts.items()):
        v, f = (part[0].vertices, part[0].faces) if part[1] is None else part
        seg = 10 * object_id + rng.integers(0, 3, size=len(v))  # three segments per object
        faces.append(f + sum(len(x) for x in vertices))
        vertices.append(v)
        segs.append(seg)
        groups.append({"id": object_id, "objectId": object_id, "segments": np.unique(seg).tolist(), "label": label})
    stray = rng.uniform([0, 0, 0.5], [4, 3, 2.0], size=(40, 3))  # vertices in no segment group
    vertices.append(stray)
    segs.append(np.full(40, 999))
    aligned = np.concatenate(vertices)
    raw = (aligned - align[:3, 3]) @ np.linalg.inv(align[:3, :3]).T
    folder = scans / scene_id
    folder.mkdir(parents=True)
    write_ply(folder / f"{scene_id}_vh_clean_2.ply", raw, np.concatenate(faces))
    (folder / f"{scene_id}.aggregation.json").write_text(json.dumps({"sceneId": f"scannet.{scene_id}", "appId": "Aggregator.v2", "segGroups": groups, "segmentsFile": f"scannet.{scene_id}_vh_clean_2.0.010000.segs.json"}))
    (folder / f"{scene_id}_vh_clean_2.0.010000.segs.json").write_text(json.dumps({"params": {"kThresh": "0.0001", "segMinVerts": "20"}, "sceneId": scene_id, "segIndices": np.concatenate(segs).tolist()}))
    matrix = " ".join(f"{x:.9f}" for x in align.reshape(-1))
    (folder / f"{scene_id}.txt").write_text(f"axisAlignment = {matrix}\ncolorHeight = 968\nsceneType = Living room / Lounge\n")
    group_of = {g["label"]: g["objectId"] for g in groups}
    offsets = np.cumsum([0] + [len(v) for v in vertices])
    return {label: np.arange(offsets[group_of[label]], offsets[group_of[label] + 1]) for label in parts}


def scan2cad_entry(scene_id, align, scan_to_world, placed):
    """placed: list of (catid, id_cad, model mesh, scene box)."""
    models = []
    for catid, id_cad, mesh, box in placed:
        to_world = scan_to_world @ np.linalg.inv(align) @ placement(mesh, box)
        frame = cad_frame(mesh.vertices, SHAPENET_AXES)
        models.append({
            "catid_cad": catid, "id_cad": id_cad, "trs": trs_dict(to_world),
            "bbox": (np.abs(SHAPENET_AXES.T) @ frame.lengths / 2).tolist(), "center": frame.center.tolist(),
            "sym": "__SYM_NONE", "keypoints_scan": {}, "keypoints_cad": {},
        })
    return {"id_scan": scene_id, "trs": trs_dict(scan_to_world), "aligned_models": models,
            "n_aligned_models": len(models)}


def scan_pose():
    """Scan -> Scan2CAD world: not the identity (world is Y-up there, plus a yaw and a shift)."""
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_euler("xz", [-90.0, 40.0], degrees=True).as_matrix()
    matrix[:3, 3] = [3.0, -1.0, 2.0]
    return matrix


# --------------------------------------------------------------------------------------- unit tests

def test_ply_reader_reads_scannet_layout_and_rejects_truncation(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3)).astype(np.float32)
    faces = rng.integers(0, 50, size=(30, 3))
    colors = rng.integers(0, 256, size=(50, 3)).astype(np.uint8)
    write_ply(tmp_path / "a.ply", points, faces, colors)
    mesh = read_ply(tmp_path / "a.ply")
    np.testing.assert_array_equal(mesh.points, points)
    np.testing.assert_array_equal(mesh.faces, faces)
    np.testing.assert_array_equal(mesh.vertices["green"], colors[:, 1])
    assert np.all(mesh.vertices["alpha"] == 255)
    data = (tmp_path / "a.ply").read_bytes()
    (tmp_path / "b.ply").write_bytes(data[:-100])
    with pytest.raises(InputError, match="truncated"):
        read_ply(tmp_path / "b.ply")
    (tmp_path / "c.ply").write_bytes(b"solid ascii\n")
    with pytest.raises(InputError, match="not a PLY"):
        read_ply(tmp_path / "c.ply")


def test_axis_alignment_and_instances(tmp_path):
    align = axis_alignment(25.0, [-1.2, 0.7, 0.05])
    text = "colorHeight = 968\naxisAlignment = " + " ".join(map(str, align.reshape(-1))) + "\n"
    (tmp_path / "s.txt").write_text(text)
    np.testing.assert_allclose(read_axis_alignment(tmp_path / "s.txt"), align)
    (tmp_path / "bad.txt").write_text("axisAlignment = 1 0 0\n")
    with pytest.raises(InputError, match="16 numbers"):
        read_axis_alignment(tmp_path / "bad.txt")

    segs = [5, 5, 7, 9, 9, 3, 7]
    groups = [{"objectId": 1, "label": "table", "segments": [9]}, {"objectId": 0, "label": "chair", "segments": [5, 7]}]
    (tmp_path / "agg.json").write_text(json.dumps({"segGroups": groups}))
    (tmp_path / "segs.json").write_text(json.dumps({"segIndices": segs}))
    instance, labels = read_instances(tmp_path / "agg.json", tmp_path / "segs.json", 7)
    assert labels == ["chair", "table"]
    np.testing.assert_array_equal(instance, [0, 0, 0, 1, 1, -1, 0])
    with pytest.raises(InputError, match="6 mesh vertices"):
        read_instances(tmp_path / "agg.json", tmp_path / "segs.json", 6)


def test_trs_and_cad_box_by_hand():
    # A quaternion (w, x, y, z) of 90 degrees about +Y maps model +Z (the back) to +X.
    trs = {"translation": [1.0, 2.0, 3.0], "rotation": [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0], "scale": [2.0, 3.0, 4.0]}
    matrix = trs_matrix(trs)
    np.testing.assert_allclose(matrix[:3, :3] @ [0, 0, 1], [4.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(matrix @ [1, 0, 0, 1], [1.0, 2.0, 1.0, 1.0], atol=1e-12)

    # Model -> scene: Y-up to Z-up (+90 degrees about x), then the trs above.
    y_to_z = np.eye(4)
    y_to_z[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    frame = cad_frame(box_mesh([-0.5, 0.0, -0.2], [0.5, 1.0, 0.2]).vertices, SHAPENET_AXES)
    np.testing.assert_allclose(frame.center, [0, 0.5, 0])
    np.testing.assert_allclose(frame.lengths, [0.4, 1.0, 1.0])
    box, tilt = cad_box(y_to_z @ matrix, frame)
    # Centre: model (0, 0.5, 0) -> scaled (0, 1.5, 0) -> rotated (0, 1.5, 0) -> +t (1, 3.5, 3) -> Y-up to Z-up.
    np.testing.assert_allclose(box[:3], [1.0, -3.0, 3.5], atol=1e-9)
    # Lengths: forward (model z) 0.4 * 4, left (model x) 1.0 * 2, up (model y) 1.0 * 3.
    np.testing.assert_allclose(box[3:6], [1.6, 2.0, 3.0], atol=1e-9)
    # Forward = model -Z -> -X after the trs; the x rotation keeps it: heading pi, wrapped to -pi.
    assert abs(abs(box[6]) - np.pi) < 1e-9 and tilt < 1e-6

    tilted = np.eye(4)
    tilted[:3, :3] = Rotation.from_euler("x", 45, degrees=True).as_matrix()
    _, tilt = cad_box(tilted @ y_to_z, frame)
    assert abs(tilt - 45.0) < 1e-6


def test_match_instances_is_one_to_one_and_thresholded():
    rng = np.random.default_rng(0)
    a = rng.uniform(-0.5, 0.5, size=(200, 3)) * [1.0, 0.5, 0.8]
    b = rng.uniform(-0.5, 0.5, size=(200, 3)) + [3, 0, 0]
    points = np.concatenate([a, b])
    instance = np.repeat([0, 1], 200)
    boxes = np.array([[0, 0, 0, 1.0, 0.5, 0.8, 0.0], [0.1, 0, 0, 1.0, 0.5, 0.8, 0.0], [3, 0, 0, 1, 1, 1, np.pi / 2],
                      [9, 9, 9, 1, 1, 1, 0.0]])
    claimed = match_instances(points, instance, np.array([True, True]), boxes, min_iou=0.1)
    np.testing.assert_array_equal(claimed, [0, -1, 1, -1])
    claimed = match_instances(points, instance, np.array([False, True]), boxes, min_iou=0.1)
    np.testing.assert_array_equal(claimed, [-1, -1, 1, -1])


def test_shipped_split_lists():
    rfdnet = split_lists("rfdnet")
    assert [len(rfdnet[s]) for s in ("train", "val", "test")] == [1181, 311, 311]
    official = split_lists("scannetv2")
    assert len(official["train"]) == 1201 and len(official["val"]) == 312
    assert not set(rfdnet["train"]) & set(rfdnet["val"])
    with pytest.raises(InputError, match="unknown split list"):
        split_lists("sunrgbd")


def test_class_mapping_by_synset():
    assert SYNSET_CLASSES == {
        "04379243": CLASS_IDS["table"], "03001627": CLASS_IDS["chair"], "02871439": CLASS_IDS["bookshelf"],
        "04256520": CLASS_IDS["sofa"], "02747177": CLASS_IDS["trash_bin"], "02933112": CLASS_IDS["cabinet"],
        "03211117": CLASS_IDS["display"], "02808440": CLASS_IDS["bathtub"],
    }


# --------------------------------------------------------------------------------- scene conversion

SCENE_ALIGN = axis_alignment(25.0, [-1.2, 0.7, 0.05])


def write_fixture_scene(scans, scene_id="scene0000_00", align=SCENE_ALIGN, seed=0):
    """The two-object scene plus an unmatched display and a lamp outside the 8 classes -> (entry, vertex groups)."""
    groups = write_scene(scans, scene_id, align, np.random.default_rng(seed))
    placed = [(CHAIR, "c0", chair_model(), CHAIR_BOX), (TABLE, "t0", table_model(), TABLE_BOX),
              (DISPLAY, "d0", display_model(), DISPLAY_BOX), (LAMP, "l0", chair_model(), LAMP_BOX)]
    return scan2cad_entry(scene_id, align, scan_pose(), placed), groups


def assert_box_close(box, expected):
    np.testing.assert_allclose(box[:3], expected[:3], atol=0.01)
    np.testing.assert_allclose(box[3:6], expected[3:6], atol=0.01)
    dh = (box[6] - expected[6] + np.pi) % (2 * np.pi) - np.pi
    assert abs(np.degrees(dh)) < 1.0, f"heading off by {np.degrees(dh):.2f} degrees"


def test_convert_scene_boxes_labels_and_classes(tmp_path):
    entry, groups = write_fixture_scene(tmp_path)
    (tmp_path / "full_annotations.json").write_text(json.dumps([entry]))
    annotation = load_annotations(tmp_path / "full_annotations.json")["scene0000_00"]
    shapes = {f"{c}/{i}": ModelShape(f"s-{i}", cad_frame(m.vertices, SHAPENET_AXES))
              for c, i, m in [(CHAIR, "c0", chair_model()), (TABLE, "t0", table_model()), (DISPLAY, "d0", display_model())]}
    scene, stats = convert_scene(ScanFiles.of(tmp_path, "scene0000_00"), annotation, shapes, ScanNetConfig())

    assert list(scene.shape_ids) == ["s-c0", "s-t0", "s-d0"]  # the lamp is no class
    assert list(scene.box_classes) == [CLASS_IDS["chair"], CLASS_IDS["table"], CLASS_IDS["display"]]
    for box, expected in zip(scene.boxes, [CHAIR_BOX, TABLE_BOX, DISPLAY_BOX]):
        assert_box_close(box, expected)
    # Points come back axis-aligned: the chair's scanned vertices lie inside its box.
    chair_points = scene.points[groups["chair"]]
    local = (chair_points - CHAIR_BOX[:3]) @ rotz(CHAIR_BOX[6])
    assert np.all(np.abs(local) <= CHAIR_BOX[3:6] / 2 + 1e-4)
    for k, label in enumerate(["chair", "table"]):
        assert np.all(scene.instance_ids[groups[label]] == k)
        assert np.all(scene.semantic_ids[groups[label]] == scene.box_classes[k])
    others = np.concatenate([groups["floor"], groups["wall"], groups["lamp"]])
    assert np.all(scene.instance_ids[others] == -1) and np.all(scene.semantic_ids[others] == -1)
    assert not np.any(scene.instance_ids == 2)  # the display matched no instance but stays ground truth
    assert stats["objects"] == 3 and stats["matched"] == 2 and stats["classes"]["display"] == 1


def test_importer_axes_are_shapenet_convention():
    np.testing.assert_array_equal(MODEL_AXES, SHAPENET_AXES)


# ------------------------------------------------------------------------------ the whole converter

FAST_SHAPES = ScanNetConfig(shapes=ImportConfig(watertight=WatertightConfig(resolution=48)))
VAL_ALIGN = axis_alignment(-70.0, [0.4, -2.0, 0.0])


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """scene0000_00 (train) and scene0011_00 (val, test) convert; scene0000_01 has a truncated PLY,
    scene0000_02 no aggregation file, scene0011_01 no Scan2CAD entry."""
    base = tmp_path_factory.mktemp("scannet")
    scans, shapenet, out = base / "scans", base / "ShapeNetCore.v2", base / "root"
    for catid, id_cad, mesh in [(CHAIR, "c0", chair_model()), (TABLE, "t0", table_model()), (DISPLAY, "d0", display_model())]:
        write_obj(shapenet / catid / id_cad / "models" / "model_normalized.obj", mesh)
    entries, groups = [], {}
    for i, (scene_id, align) in enumerate([("scene0000_00", SCENE_ALIGN), ("scene0011_00", VAL_ALIGN),
                                           ("scene0000_01", SCENE_ALIGN), ("scene0000_02", SCENE_ALIGN)]):
        entry, groups[scene_id] = write_fixture_scene(scans, scene_id, align, seed=i)
        entries.append(entry)
    write_scene(scans, "scene0011_01", SCENE_ALIGN, np.random.default_rng(9))
    ply = scans / "scene0000_01" / "scene0000_01_vh_clean_2.ply"
    ply.write_bytes(ply.read_bytes()[: ply.stat().st_size // 2])
    (scans / "scene0000_02" / "scene0000_02.aggregation.json").unlink()
    annotations = base / "full_annotations.json"
    annotations.write_text(json.dumps(entries))
    report = prepare_scannet(scans, annotations, shapenet, out, workers=1, config=FAST_SHAPES)
    return {"scans": scans, "shapenet": shapenet, "annotations": annotations, "out": out, "report": report,
            "groups": groups}


def test_converter_writes_scenes_splits_and_report(converted):
    out, report = converted["out"], converted["report"]
    assert read_split(out, "train") == ["scene0000_00"]
    assert read_split(out, "val") == read_split(out, "test") == ["scene0011_00"]
    assert read_meta(out)["params"]["split_list"] == "rfdnet"
    assert report["scenes"] == {"converted": 2, "existing": 0, "skipped": 3}
    assert "truncated" in report["skipped"]["scene0000_01"]
    assert "aggregation.json: no such file" in report["skipped"]["scene0000_02"]
    assert report["skipped"]["scene0011_01"] == "no Scan2CAD annotation"
    assert report["shapes"] == {"imported": 3, "existing": 0, "failed": {}}
    assert report["objects"]["objects"] == 6 and report["objects"]["unmatched"] == 2  # the displays
    assert "scene0000_00" not in report["absent"]["train"] and len(report["absent"]["train"]) == 1181 - 3
    on_disk = json.loads((out / "prepare_report.json").read_text())
    assert on_disk["skipped"] == report["skipped"]

    for scene_id in ("scene0000_00", "scene0011_00"):
        scene, groups = load_scene(scene_path(out, scene_id)), converted["groups"][scene_id]
        for box, expected in zip(scene.boxes, [CHAIR_BOX, TABLE_BOX, DISPLAY_BOX]):
            assert_box_close(box, expected)
        assert list(scene.box_classes) == [CLASS_IDS["chair"], CLASS_IDS["table"], CLASS_IDS["display"]]
        assert np.all(scene.instance_ids[groups["chair"]] == 0) and np.all(scene.instance_ids[groups["table"]] == 1)
        assert np.all(scene.semantic_ids[groups["chair"]] == CLASS_IDS["chair"])
        assert np.all(scene.semantic_ids[groups["table"]] == CLASS_IDS["table"])
        assert np.all(scene.instance_ids[groups["lamp"]] == -1) and np.all(scene.semantic_ids[groups["floor"]] == -1)
        assert len(scene.points) == sum(len(g) for g in groups.values()) + 40  # every vertex, strays too


def test_shape_placed_by_its_box_covers_the_cad_model(converted):
    """The imported canonical shape, placed by the scene box, lands on the Scan2CAD-placed model;
    turned around (heading + pi) it does not: box and shape agree on the front."""
    out = converted["out"]
    scene = load_scene(scene_path(out, "scene0000_00"))
    annotation = load_annotations(converted["annotations"])["scene0000_00"]
    to_scene = SCENE_ALIGN @ np.linalg.inv(annotation.scan_to_world)
    for k, (mesh, model) in enumerate([(chair_model(), annotation.models[0]), (table_model(), annotation.models[1])]):
        cad = trimesh.Trimesh(mesh.vertices, mesh.faces).apply_transform(to_scene @ model.to_world)
        cad_surface = cKDTree(cad.sample(5000, seed=0))
        canonical = load_shape_mesh(out, scene.shape_ids[k])
        placed = canonical_to_scene(canonical.vertices, scene.boxes[k])
        turned = canonical_to_scene(canonical.vertices, scene.boxes[k] + np.r_[np.zeros(6), np.pi])
        near, far = cad_surface.query(placed)[0].mean(), cad_surface.query(turned)[0].mean()
        assert near < 0.02, f"{scene.shape_ids[k]}: placed shape {near:.3f} m from the CAD surface"
        assert far > 2 * near + 0.02


def test_converter_resumes_without_redoing_work(converted):
    out = converted["out"]
    before = scene_path(out, "scene0000_00").read_bytes()
    report = prepare_scannet(converted["scans"], converted["annotations"], converted["shapenet"], out,
                             workers=1, config=FAST_SHAPES)
    assert report["scenes"] == {"converted": 0, "existing": 2, "skipped": 3}
    assert report["shapes"]["existing"] == 3 and report["shapes"]["imported"] == 0
    assert report["objects"]["objects"] == 6  # statistics of the kept scenes carry over
    assert scene_path(out, "scene0000_00").read_bytes() == before


def test_cli_missing_scan2cad_file_is_one_line_exit_2(converted, tmp_path, capsys):
    code = main(["prepare", "scannet", "--scannet", str(converted["scans"]), "--scan2cad",
                 str(tmp_path / "full_annotations.json"), "--shapenet", str(converted["shapenet"]),
                 "--out", str(tmp_path / "root")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "full_annotations.json: no such file" in err
    assert not (tmp_path / "root").exists()


def test_parallel_conversion_gives_the_same_files(converted, tmp_path):
    out = tmp_path / "root"
    report = prepare_scannet(converted["scans"], converted["annotations"], converted["shapenet"], out,
                             workers=2, config=FAST_SHAPES)
    assert report["scenes"]["converted"] == 2 and set(report["skipped"]) == set(converted["report"]["skipped"])
    for scene_id in ("scene0000_00", "scene0011_00"):
        assert scene_path(out, scene_id).read_bytes() == scene_path(converted["out"], scene_id).read_bytes()
