"""Where room objects come from: a shape source draws one object of a class, in its canonical frame.

Sources are pluggable: procedural furniture (`rfdnet.data.synth.furniture`) and imported CAD
libraries (`rfdnet.data.shapes`) both hand rooms an `ObjectShape`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import trimesh

from rfdnet.data.scene import ShapeSamples


@dataclass
class ObjectShape:
    """One object ready to be placed in a room.

    mesh: watertight, canonical frame (fills [-0.5, 0.5]^3, forward +x, up +z);
    size: (3,) metres, the box lengths forward x left x up; samples: occupancy and surface samples
    (None for distractors, which have no shape ground truth); class_id: 0..7, or -1 for a
    distractor; source: where it came from (e.g. "procedural", "sweethome3d:<model>"); kind: a
    finer label for statistics and placement (e.g. "chair/sled", "bed", "lamp").
    """

    mesh: trimesh.Trimesh
    size: np.ndarray
    samples: ShapeSamples | None
    class_id: int
    source: str
    kind: str


class ShapeSource(Protocol):
    def draw(self, class_id: int, rng: np.random.Generator) -> ObjectShape:
        """An object of class `class_id` (0..7), with samples."""

    def draw_distractor(self, rng: np.random.Generator) -> ObjectShape:
        """An object of another kind (class -1), without samples."""
