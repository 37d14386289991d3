import numpy as np
import pytest

from rfdnet.classes import CLASS_IDS
from rfdnet.eval.ap import average_precision, evaluate_instances, match_detections
from rfdnet.eval.detection import evaluate_detections

CHAIR, TABLE, SOFA = CLASS_IDS["chair"], CLASS_IDS["table"], CLASS_IDS["sofa"]


def cube(x, y=0.0, size=1.0):
    return [x, y, size / 2, size, size, size, 0.0]


def gt(boxes, classes):
    return {"boxes": np.array(boxes, dtype=float).reshape(-1, 7), "classes": np.array(classes, dtype=int)}


def pred(boxes, classes, scores):
    return {**gt(boxes, classes), "scores": np.array(scores, dtype=float)}


@pytest.mark.parametrize("mode", ["voc07", "area"])
def test_perfect_predictions_score_one(mode):
    gts = [gt([cube(0), cube(3), cube(6, size=2)], [CHAIR, CHAIR, TABLE]), gt([cube(1, 1)], [SOFA])]
    preds = [pred(g["boxes"], g["classes"], np.linspace(0.9, 0.5, len(g["classes"]))) for g in gts]
    result = evaluate_detections(preds, gts, ap_mode=mode)
    assert list(result) == [0.25, 0.5]
    for r in result.values():
        assert r["mAP"] == pytest.approx(1.0)
        assert r["AP"] == pytest.approx({"table": 1.0, "chair": 1.0, "sofa": 1.0})
        assert r["AR"] == pytest.approx({"table": 1.0, "chair": 1.0, "sofa": 1.0})


def test_false_positive_ranked_above_true_positive():
    # ranked FP, TP with 1 GT: precision (0, 1/2), recall (0, 1).
    # voc07: every recall level 0..1 is reached at precision 1/2 -> 11 * (1/2) / 11 = 0.5.
    # area: envelope 1/2 over recall 0 -> 1 -> 0.5.
    gts = [gt([cube(0)], [CHAIR])]
    preds = [pred([cube(5), cube(0)], [CHAIR, CHAIR], [0.9, 0.8])]
    for mode in ("voc07", "area"):
        r = evaluate_detections(preds, gts, iou_thresholds=(0.5,), ap_mode=mode)[0.5]
        assert r["AP"]["chair"] == pytest.approx(0.5)
        assert r["AR"]["chair"] == pytest.approx(1.0)


def test_tp_fp_tp_differs_between_modes():
    # ranked TP, FP, TP with 2 GT: precision (1, 1/2, 2/3), recall (1/2, 1/2, 1).
    # voc07: levels 0..0.5 (6 of them) reach precision 1, levels 0.6..1 (5) reach 2/3
    #        -> (6 + 5 * 2/3) / 11 = 28/33.
    # area: envelope 1 on recall [0, 1/2], 2/3 on [1/2, 1] -> 1/2 + 1/3 = 5/6.
    assert average_precision([0.9, 0.8, 0.7], [True, False, True], 2, "voc07") == pytest.approx(28 / 33)
    assert average_precision([0.9, 0.8, 0.7], [True, False, True], 2, "area") == pytest.approx(5 / 6)
    # the ranking comes from the scores, not the order given
    assert average_precision([0.7, 0.9, 0.8], [True, True, False], 2, "voc07") == pytest.approx(28 / 33)


def test_duplicate_detections_are_false_positives():
    # GT A at x=0, B at x=2; ranked: A (TP), A again (FP, duplicate), B (TP) -> 28/33 and 5/6 as above.
    gts = [gt([cube(0), cube(2)], [CHAIR, CHAIR])]
    preds = [pred([cube(0), cube(0.05), cube(2)], [CHAIR] * 3, [0.9, 0.8, 0.7])]
    assert evaluate_detections(preds, gts, ap_mode="voc07")[0.25]["AP"]["chair"] == pytest.approx(28 / 33)
    assert evaluate_detections(preds, gts, ap_mode="area")[0.25]["AP"]["chair"] == pytest.approx(5 / 6)


def test_duplicate_does_not_fall_back_to_a_free_ground_truth():
    # GT A at x=0, B at x=0.6. The second detection (x=0.2) overlaps A by 2/3 and B by 0.43 > 0.25,
    # but its best match A is taken, so it is a false positive and B stays unmatched.
    # precision (1, 1/2), recall (1/2, 1/2): voc07 6/11, area 1/2, AR 1/2.
    gts = [gt([cube(0), cube(0.6)], [CHAIR, CHAIR])]
    preds = [pred([cube(0), cube(0.2)], [CHAIR, CHAIR], [0.9, 0.8])]
    voc = evaluate_detections(preds, gts, iou_thresholds=(0.25,))[0.25]
    assert voc["AP"]["chair"] == pytest.approx(6 / 11)
    assert voc["AR"]["chair"] == pytest.approx(0.5)
    assert evaluate_detections(preds, gts, iou_thresholds=(0.25,), ap_mode="area")[0.25]["AP"]["chair"] == (
        pytest.approx(0.5)
    )


def test_class_with_ground_truth_and_no_predictions_scores_zero():
    gts = [gt([cube(0), cube(3)], [CHAIR, TABLE])]
    preds = [pred([cube(0), cube(8)], [CHAIR, SOFA], [0.9, 0.9])]
    r = evaluate_detections(preds, gts)[0.25]
    assert r["AP"] == pytest.approx({"table": 0.0, "chair": 1.0})  # sofa has no GT: left out
    assert r["AR"]["table"] == 0.0
    assert r["mAP"] == pytest.approx(0.5)


def test_iou_threshold_effect():
    # Unit cubes offset by d overlap (1 - d) / (1 + d) = 0.4 for d = 3/7.
    gts = [gt([cube(0)], [CHAIR])]
    preds = [pred([cube(3 / 7)], [CHAIR], [0.7])]
    result = evaluate_detections(preds, gts, iou_thresholds=(0.25, 0.5))
    assert result[0.25]["AP"]["chair"] == pytest.approx(1.0)
    assert result[0.5]["AP"]["chair"] == 0.0
    assert result[0.5]["AR"]["chair"] == 0.0


def test_predictions_never_match_another_scenes_ground_truth():
    # Scene 0: a chair and a TP at 0.6. Scene 1: no chair, a prediction exactly where scene 0's
    # chair is, at 0.9. Over all scenes it ranks FP, TP against 1 GT -> AP 0.5.
    gts = [gt([cube(0)], [CHAIR]), gt([cube(4)], [TABLE])]
    preds = [pred([cube(0)], [CHAIR], [0.6]), pred([cube(0), cube(4)], [CHAIR, TABLE], [0.9, 0.5])]
    r = evaluate_detections(preds, gts)[0.25]
    assert r["AP"]["chair"] == pytest.approx(0.5)
    assert r["AP"]["table"] == pytest.approx(1.0)
    alone = evaluate_detections([pred([], [], []), preds[1]], gts)[0.25]
    assert alone["AP"]["chair"] == 0.0


def test_values_lie_in_unit_interval_on_random_scenes():
    rng = np.random.default_rng(0)
    gts, preds = [], []
    for _ in range(5):
        g = np.concatenate([rng.uniform(0, 4, (6, 3)), rng.uniform(0.4, 1.5, (6, 3)), rng.uniform(-3, 3, (6, 1))], 1)
        p = g[rng.integers(0, 6, 10)] + rng.normal(0, 0.15, (10, 7))
        p[:, 3:6] = np.abs(p[:, 3:6])
        gts.append(gt(g, rng.integers(0, 3, 6)))
        preds.append(pred(p, rng.integers(0, 3, 10), rng.random(10)))
    for mode in ("voc07", "area"):
        for r in evaluate_detections(preds, gts, ap_mode=mode).values():
            values = [r["mAP"], *r["AP"].values(), *r["AR"].values()]
            assert all(0.0 <= v <= 1.0 for v in values)
            assert set(r["AP"]) == {"table", "chair", "bookshelf"}


def test_threshold_keys_are_floats_as_given():
    gts = [gt([cube(0)], [CHAIR])]
    result = evaluate_detections([pred([cube(0)], [CHAIR], [1.0])], gts, iou_thresholds=[0.5, 0.7])
    assert list(result) == [0.5, 0.7] and all(isinstance(k, float) for k in result)


def test_match_detections_with_any_overlap():
    # The shared core takes overlap matrices from any metric (mesh IoU for completion mAP).
    scores = [np.array([0.2, 0.9]), np.array([0.5])]
    overlaps = [np.array([[0.8, 0.1], [0.7, 0.6]]), np.zeros((1, 0))]
    ranked, tp = match_detections(scores, overlaps, 0.5)
    assert ranked.tolist() == [0.9, 0.5, 0.2]
    assert tp.tolist() == [True, False, False]  # the 0.2 detection's best GT (col 0) is taken

    def overlap(scene, pi, gi):
        return np.full((len(pi), len(gi)), 0.6)

    r = evaluate_instances([np.array([CHAIR])], [np.array([0.5])], [np.array([CHAIR, CHAIR])], overlap, (0.5,))
    assert r[0.5]["AR"]["chair"] == pytest.approx(0.5)


def sequential_matching(scores, overlaps, threshold):
    """VoteNet's loop, one detection at a time: the oracle for the vectorised matching."""
    flat = [(score, s, i) for s, per_scene in enumerate(scores) for i, score in enumerate(per_scene)]
    # The reference's order, ties included: numpy's default argsort of the negated scores.
    flat = [flat[k] for k in np.argsort(-np.array([f[0] for f in flat], dtype=np.float64))]
    taken = [np.zeros(o.shape[1], dtype=bool) for o in overlaps]
    tp = []
    for _, s, i in flat:
        row = overlaps[s][i]
        j = int(np.argmax(row)) if row.size else -1
        hit = j >= 0 and row[j] > threshold and not taken[s][j]
        if hit:
            taken[s][j] = True
        tp.append(hit)
    return np.array([f[0] for f in flat]), np.array(tp, dtype=bool)


def test_match_detections_equals_the_sequential_loop():
    rng = np.random.default_rng(3)
    for _ in range(20):
        num_scenes = int(rng.integers(1, 5))
        scores = [rng.integers(0, 5, int(rng.integers(0, 12))) / 4 for _ in range(num_scenes)]  # with ties
        overlaps = [rng.random((len(sc), int(rng.integers(0, 4)))) ** 2 for sc in scores]
        ranked, tp = match_detections(scores, overlaps, 0.3)
        expected_ranked, expected_tp = sequential_matching(scores, overlaps, 0.3)
        np.testing.assert_array_equal(ranked, expected_ranked)
        np.testing.assert_array_equal(tp, expected_tp)


@pytest.mark.parametrize(
    "preds, gts, kwargs",
    [
        ([pred([cube(0)], [CHAIR], [1.0])], [], {}),
        ([pred([cube(0)], [CHAIR], [1.0])], [gt([cube(0)], [CHAIR])], {"ap_mode": "coco"}),
        ([{"boxes": np.zeros((1, 6)), "classes": [CHAIR], "scores": [1.0]}], [gt([cube(0)], [CHAIR])], {}),
        ([pred([cube(0)], [CHAIR], [1.0])], [{"boxes": np.zeros((1, 7))}], {}),
        ([{**pred([cube(0)], [CHAIR], [1.0]), "scores": np.ones(2)}], [gt([cube(0)], [CHAIR])], {}),
        ([pred([cube(0)], [12], [1.0])], [gt([cube(0)], [CHAIR])], {}),
        ([pred([cube(0)], [CHAIR], [1.0])], [gt([cube(0)], [CHAIR])], {"iou_thresholds": (1.5,)}),
        ([pred([], [], [])], [gt([], [])], {}),
    ],
)
def test_bad_input_raises(preds, gts, kwargs):
    with pytest.raises(ValueError):
        evaluate_detections(preds, gts, **kwargs)
