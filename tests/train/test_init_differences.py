"""--init from weights made with other network switches than the config: named on stderr."""

import dataclasses

from rfdnet.config import RfDNetConfig, config_to_dict
from rfdnet.train.trainer import init_differences


def test_switches_that_keep_the_weights_shapes_are_compared():
    config = RfDNetConfig()
    stored = config_to_dict(config)
    assert init_differences({"config": stored}, config) == []
    del stored["shape"]["align_to_unit_box"], stored["detector"]["fps"]  # made before the keys: ours
    assert init_differences({"config": stored}, config) == ["detector.fps", "shape.align_to_unit_box"]
    c2 = dataclasses.replace(config, shape=dataclasses.replace(config.shape, skip_propagation="points"))
    assert init_differences({"config": config_to_dict(config)}, c2) == ["shape.skip_propagation"]
    assert init_differences({}, config) == []


def test_a_detector_alone_is_compared_on_the_detector_switches_only():
    config = RfDNetConfig()
    c2 = dataclasses.replace(config, shape=dataclasses.replace(config.shape, skip_propagation="points"),
                             detector=dataclasses.replace(config.detector, fps="approximate"))
    detector_only = {"config": config_to_dict(config), "model": {"backbone.sa1.weight": None}}
    assert init_differences(detector_only, c2) == ["detector.fps"]
