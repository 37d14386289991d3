"""rfdnet: point scene understanding by semantic instance reconstruction (RfD-Net, CVPR 2021)."""

from rfdnet.classes import CLASS_NAMES, NUM_CLASSES

__version__ = "0.1.0"
__all__ = ["CLASS_NAMES", "NUM_CLASSES", "DetectedObject", "RfDNet", "__version__", "load_model", "predict",
           "read_points"]


def __getattr__(name: str):
    # The network imports torch; `rfdnet` itself stays light for the commands that do not need it.
    if name in ("load_model", "predict", "DetectedObject"):
        from rfdnet import api

        return getattr(api, name)
    if name == "read_points":  # numpy only: a scan file -> (N, 3) float32 metres, or one InputError
        from rfdnet.data.io import read_points

        return read_points
    if name == "RfDNet":
        from rfdnet.model.rfdnet import RfDNet

        return RfDNet
    raise AttributeError(f"module 'rfdnet' has no attribute {name!r}")
