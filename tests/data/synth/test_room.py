import numpy as np
import pytest
import trimesh

from rfdnet.classes import NUM_CLASSES, REFERENCE_MEAN_SIZES
from rfdnet.data.shape_sampling import sample_shape
from rfdnet.data.synth.room import (
    BATHTUB, BOOKSHELF, CABINET, CHAIR, DISPLAY, LAYOUTS, TABLE, RoomConfig, footprints_overlap, generate_layout,
    make_room,
)
from rfdnet.data.synth.sources import ObjectShape


class BoxSource:
    """Boxes of the reference sizes: a fast ShapeSource for tests."""

    def draw(self, class_id: int, rng: np.random.Generator) -> ObjectShape:
        mesh = trimesh.creation.box()
        size = REFERENCE_MEAN_SIZES[class_id] * rng.uniform(0.85, 1.15, 3)
        samples = sample_shape(mesh, rng, num_uniform=64, num_near=64, num_surface=64)
        return ObjectShape(mesh, size, samples, class_id, "test-box", f"class{class_id}/box")

    def draw_distractor(self, rng: np.random.Generator) -> ObjectShape:
        return ObjectShape(trimesh.creation.box(), rng.uniform(0.3, 1.5, 3), None, -1, "test-box", "distractor/box")


@pytest.fixture(scope="module")
def layouts():
    return [generate_layout(BoxSource(), np.random.default_rng(seed)) for seed in range(24)]


def test_footprints_overlap_cases():
    a = np.array([0.0, 0.0, 1.0, 1.0, 0.0])
    others = np.array([
        [0.9, 0.0, 1.0, 1.0, 0.0],           # overlapping
        [1.2, 0.0, 1.0, 1.0, 0.0],           # 0.2 apart
        [1.03, 0.0, 1.0, 1.0, 0.0],          # 3 cm apart: inside a 5 cm clearance
        [1.15, 1.15, 1.0, 1.0, np.pi / 4],   # bounding boxes overlap, the diamond does not
        [0.0, 0.0, 0.2, 0.2, 0.3],           # inside
    ])
    assert footprints_overlap(a, others).tolist() == [True, False, False, False, True]
    assert footprints_overlap(a, others, clearance=0.05).tolist() == [True, False, True, False, True]


def test_rooms_in_range_and_walls_outside_floor():
    config = RoomConfig()
    shapes = set()
    for seed in range(12):
        room = make_room(np.random.default_rng(seed), config)
        extent = room.bounds[1] - room.bounds[0]
        assert np.all(extent >= config.side[0] - 1e-9) and np.all(extent <= config.side[1] + 1e-9)
        assert config.wall_height[0] <= room.height <= config.wall_height[1]
        assert len(room.outline) in (4, 6) and room.area > 0  # counter-clockwise: positive area
        shapes.add(len(room.outline))
        # Floor points a few cm inside the outline are in no wall.
        probe = np.random.default_rng(seed).uniform(room.bounds[0], room.bounds[1], (400, 2))
        probe = probe[room.contains(probe, margin=0.02)]
        points = np.column_stack([probe, np.full(len(probe), 1.0)])
        for wall in room.meshes[1:]:
            assert not wall.contains(points).any()
        assert len(room.doorways) >= 1
    assert shapes == {4, 6}  # both rectangular and L-shaped rooms come out


@pytest.mark.parametrize("seed", [0, 3])  # an L room with a door and an opening; a rectangle with two
def test_walls_close_the_room_except_at_doorways(seed):
    room = make_room(np.random.default_rng(seed))
    start, direction, inward, length = room.edges()

    def in_wall(xy, z):
        return any(wall.contains([[*xy, z]])[0] for wall in room.meshes[1:])

    for i in range(len(start)):
        doors = [d for d in room.doorways if d.edge == i]
        for t in np.linspace(0.05, length[i] - 0.05, 25):
            xy = start[i] + direction[i] * t - inward[i] * 0.03  # 3 cm into the wall
            door = next((d for d in doors if d.start <= t <= d.end), None)
            assert in_wall(xy, 1.0) == (door is None)
            if door is not None and door.top < room.height:  # the lintel above a door
                assert in_wall(xy, (door.top + room.height) / 2)


def test_objects_stand_without_intersecting(layouts):
    config = RoomConfig()
    for layout in layouts:
        labelled = layout.labelled
        assert config.objects[0] <= len(labelled) <= config.objects[1]
        floor = [o for o in layout.objects if o.support < 0]
        footprints = np.array([o.box[[0, 1, 3, 4, 6]] for o in floor])
        for i, fp in enumerate(footprints):
            others = np.delete(footprints, i, axis=0)
            assert not footprints_overlap(fp, others, config.clearance - 1e-6).any()
        for o in layout.objects:
            corners = trimesh.bounds.corners(np.array([-o.box[3:6] / 2, o.box[3:6] / 2]))[:, :2]
            c, s = np.cos(o.box[6]), np.sin(o.box[6])
            xy = corners @ np.array([[c, s], [-s, c]]) + o.box[:2]
            assert layout.room.contains(xy).all()
            base = 0.0 if o.support < 0 else layout.objects[o.support].box[2] + layout.objects[o.support].box[5] / 2
            assert o.box[2] == pytest.approx(base + o.box[5] / 2)
            assert -np.pi <= o.box[6] < np.pi


def test_displays_stand_on_tables_and_cabinets(layouts):
    displays = 0
    for layout in layouts:
        for o in layout.objects:
            if o.class_id == DISPLAY:
                displays += 1
                support = layout.objects[o.support]
                assert support.class_id in (TABLE, CABINET)
                # Its centre lies on the support's top.
                c, s = np.cos(support.box[6]), np.sin(support.box[6])
                local = (o.box[:2] - support.box[:2]) @ np.array([[c, -s], [s, c]])
                assert np.all(np.abs(local) <= support.box[3:5] / 2)
    assert displays >= 10


def test_wall_objects_back_onto_a_wall_facing_in(layouts):
    config = RoomConfig()
    for layout in layouts:
        start, direction, inward, length = layout.room.edges()
        for o in layout.labelled:
            if o.class_id not in (BOOKSHELF, CABINET, BATHTUB):
                continue
            forward = np.array([np.cos(o.box[6]), np.sin(o.box[6])])
            back = o.box[:2] - forward * o.box[3] / 2
            # Some edge: normal = forward, and the back centre lies on it within the wall gap.
            distance = np.einsum("ij,ij->i", back - start, inward)
            along = np.einsum("ij,ij->i", back - start, direction)
            match = ((inward @ forward) > 1 - 1e-6) & (distance >= config.wall_gap[0] - 1e-6) \
                & (distance <= config.wall_gap[1] + 1e-6) & (along >= 0) & (along <= length)
            assert match.any()


def test_chairs_face_their_tables(layouts):
    facing = 0
    for layout in layouts:
        tables = [o for o in layout.objects if o.class_id == TABLE]
        for o in layout.labelled:
            if o.class_id != CHAIR or not tables:
                continue
            centres = np.array([t.box[:2] for t in tables])
            nearest = centres[np.argmin(np.linalg.norm(centres - o.box[:2], axis=1))]
            to_table = nearest - o.box[:2]
            if np.linalg.norm(to_table) < 1.5:
                forward = np.array([np.cos(o.box[6]), np.sin(o.box[6])])
                facing += 1
                assert forward @ to_table / np.linalg.norm(to_table) > 0.5
    assert facing >= 10


def test_class_mix_is_balanced_and_distractors_present(layouts):
    counts = np.zeros(NUM_CLASSES, dtype=int)
    distractors = 0
    for layout in layouts:
        for o in layout.labelled:
            counts[o.class_id] += 1
        distractors += len(layout.distractors)
    share = counts / counts.sum()
    assert share.min() > 0.06, share
    assert share.max() < 0.25, share
    assert distractors >= len(layouts)


def test_same_generator_same_layout():
    a = generate_layout(BoxSource(), np.random.default_rng(7))
    b = generate_layout(BoxSource(), np.random.default_rng(7))
    assert np.array_equal(np.stack([o.box for o in a.objects]), np.stack([o.box for o in b.objects]))
    assert np.array_equal(a.room.outline, b.room.outline)


def test_scene_mesh_fills_its_box(layouts):
    layout = layouts[0]
    meshes, labels = layout.scan_meshes()
    assert len(meshes) == len(layout.room.meshes) + len(layout.objects)
    assert sorted(labels[labels >= 0].tolist()) == list(range(len(layout.labelled)))
    for obj in layout.objects:
        mesh = obj.scene_mesh()
        local = (mesh.vertices - obj.box[:3]) @ trimesh.transformations.rotation_matrix(obj.box[6], [0, 0, 1])[:3, :3]
        assert np.allclose(np.abs(local).max(axis=0), obj.box[3:6] / 2)


def test_free_floor_avoids_furniture(layouts):
    layout = layouts[1]
    probe = np.random.default_rng(0).uniform(layout.room.bounds[0], layout.room.bounds[1], (2000, 2))
    free = layout.is_free(probe, 0.3)
    assert free.any()
    for o in layout.objects:
        if o.support < 0:
            local = (probe[free] - o.box[:2]) @ np.array([[np.cos(o.box[6]), -np.sin(o.box[6])],
                                                          [np.sin(o.box[6]), np.cos(o.box[6])]])
            assert not np.all(np.abs(local) <= o.box[3:5] / 2 + 0.3 - 1e-9, axis=1).any()


class RoundTableSource(BoxSource):
    """Tables with a round top filling their box: the box corners hold nothing."""

    def draw(self, class_id: int, rng: np.random.Generator) -> ObjectShape:
        shape = super().draw(class_id, rng)
        if class_id == TABLE:
            shape.mesh = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=48)
        return shape


def test_things_on_round_tables_rest_on_the_top():
    on_tables = 0
    for seed in range(16):
        layout = generate_layout(RoundTableSource(), np.random.default_rng(seed))
        for o in layout.objects:
            if o.support < 0 or layout.objects[o.support].class_id != TABLE:
                continue
            on_tables += 1
            table = layout.objects[o.support].box
            assert o.box[2] - o.box[5] / 2 == pytest.approx(table[2] + table[5] / 2, abs=1e-6)
            c, s = np.cos(o.box[6]), np.sin(o.box[6])
            half = o.box[3:5] / 2 * 0.95
            corners = np.array([[sx * half[0], sy * half[1]] for sx in (-1, 1) for sy in (-1, 1)])
            world = corners @ np.array([[c, s], [-s, c]]) + o.box[:2]
            tc, ts = np.cos(table[6]), np.sin(table[6])
            local = (world - table[:2]) @ np.array([[tc, -ts], [ts, tc]])
            assert np.all(np.sum((local / (table[3:5] / 2)) ** 2, axis=1) <= 1.0 + 1e-6)  # inside the ellipse
    assert on_tables >= 5


@pytest.fixture(scope="module")
def scattered():
    return [generate_layout(BoxSource(), np.random.default_rng(seed), LAYOUTS["scatter"]) for seed in range(12)]


def test_scattered_rooms_are_small_full_and_at_any_heading(scattered):
    config = LAYOUTS["scatter"]
    headings, density = [], []
    for layout in scattered:
        floor = [o for o in layout.objects if o.support < 0]
        footprints = np.array([o.box[[0, 1, 3, 4, 6]] for o in floor])
        for i, fp in enumerate(footprints):
            assert not footprints_overlap(fp, np.delete(footprints, i, axis=0), config.clearance - 1e-6).any()
        assert (layout.room.bounds[1] - layout.room.bounds[0] <= config.side[1] + 1e-9).all()
        assert len(layout.labelled) >= config.objects[0]
        headings += [o.box[6] for o in layout.labelled]
        density.append(len(layout.labelled) / layout.room.area)
    walls = [generate_layout(BoxSource(), np.random.default_rng(seed)) for seed in range(12)]

    def off_axis(h) -> float:  # share of headings more than 10 degrees from the walls' directions
        return float(np.mean(np.abs((np.asarray(h) + np.pi / 4) % (np.pi / 2) - np.pi / 4) > np.deg2rad(10)))

    assert off_axis(headings) > max(0.35, 3 * off_axis([o.box[6] for w in walls for o in w.labelled]))
    assert np.mean(density) > 1.5 * np.mean([len(w.labelled) / w.room.area for w in walls])


def test_unknown_layout_rule_is_refused():
    with pytest.raises(ValueError, match="layout rule"):
        generate_layout(BoxSource(), np.random.default_rng(0), RoomConfig(layout="grid"))
