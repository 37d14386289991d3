"""The evaluation protocol's bookkeeping: boxes after each box-moving step, and their detection mAP."""

import numpy as np

from rfdnet.detections import Detections
from rfdnet.eval.matching import GroundTruth
from rfdnet.eval.protocol import BOX_STEPS, SceneScores, detection_by_step, final_boxes

CHAIR = 1


def _detections(boxes, proposals, classes=None):
    n = len(boxes)
    return Detections(np.asarray(boxes, dtype=np.float64), np.full(n, CHAIR) if classes is None else np.asarray(classes),
                      np.linspace(0.9, 0.5, n), np.linspace(0.9, 0.5, n), np.asarray(proposals))


def test_final_boxes_take_each_meshed_proposal_s_box():
    a, b, moved = [0, 0, 0, 1, 1, 1, 0], [3, 0, 0, 1, 1, 1, 0], [0.2, 0, 0, 1, 1, 1, 0.1]
    detections = _detections([a, a, b], proposals=[4, 4, 7], classes=[CHAIR, 2, CHAIR])
    meshed = _detections([moved], proposals=[4])
    boxes = final_boxes(detections, meshed)
    np.testing.assert_array_equal(boxes, [moved, moved, b])  # both class rows of proposal 4 move
    np.testing.assert_array_equal(detections.boxes, [a, a, b])  # not in place


def test_detection_by_step_scores_the_same_rows_with_each_step_s_boxes():
    truth_box = np.array([[1.0, 1.0, 0.5, 1.0, 1.0, 1.0, 0.0]])
    truth = GroundTruth(truth_box, np.array([CHAIR]), [])
    off = truth_box + [[0.8, 0, 0, 0, 0, 0, 0]]  # IoU with the truth 0.11
    detections = _detections(off, proposals=[0])
    scores = SceneScores(detections, truth, np.zeros(0), np.zeros(0), np.zeros((0, 1)), [], 0.0,
                         step_boxes=dict(zip(BOX_STEPS, (off, truth_box, truth_box + [[0.4, 0, 0, 0, 0, 0, 0]]))))
    by_step = detection_by_step([scores], "voc07")
    assert list(by_step) == list(BOX_STEPS)
    assert by_step["detector"] == {"mAP@0.25": 0.0, "mAP@0.5": 0.0}
    assert by_step["box refiner"] == {"mAP@0.25": 1.0, "mAP@0.5": 1.0}
    assert by_step["mesh fit and floor snap"] == {"mAP@0.25": 1.0, "mAP@0.5": 0.0}  # IoU 0.43
