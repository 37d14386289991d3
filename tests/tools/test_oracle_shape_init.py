"""tools/oracle_shape_init.py: an oracle-trained encoder and decoder put into a network."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from rfdnet.geometry.transforms import scene_to_canonical
from rfdnet.model.shape import OccupancyDecoder, SkipPropagationEncoder
from rfdnet.weights import DEFAULT_WEIGHTS, load_weights, read_metadata

SCRIPT = Path(__file__).resolve().parents[2] / "tools" / "oracle_shape_init.py"


def _oracle(config) -> dict:
    sc = config.shape
    torch.manual_seed(3)
    encoder = SkipPropagationEncoder(0, sc.code_dim, sc.encoder_hidden)
    decoder = OccupancyDecoder(sc.code_dim, 32, sc.decoder_width)
    for module in (encoder, decoder):  # trained-looking batch-norm statistics, not the defaults
        for name, buffer in module.named_buffers():
            if name.endswith("running_mean"):
                buffer.normal_()
            elif name.endswith("running_var"):
                buffer.uniform_(0.5, 2.0)
    return {"encoder": encoder.state_dict(), "decoder": decoder.state_dict(), "code_dim": sc.code_dim,
            "encoder_hidden": sc.encoder_hidden, "width": sc.decoder_width, "modules": (encoder, decoder)}


def test_the_network_then_codes_and_decodes_as_the_oracle_does_whatever_the_feature_and_z(tmp_path):
    config = load_weights(DEFAULT_WEIGHTS).config
    oracle = _oracle(config)
    encoder, decoder = oracle.pop("modules")
    torch.save(oracle, tmp_path / "oracle.pt")
    out = tmp_path / "init.safetensors"
    result = subprocess.run([sys.executable, str(SCRIPT), "--weights", str(DEFAULT_WEIGHTS), "--oracle",
                             str(tmp_path / "oracle.pt"), "--out", str(out)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert read_metadata(out)["stages"] == read_metadata(DEFAULT_WEIGHTS)["stages"]

    network = load_weights(out).eval()
    encoder.eval(), decoder.eval()
    points, queries = torch.randn(3, 64, 3), torch.randn(3, 40, 3)
    with torch.no_grad():
        code = network.encoder(points, torch.randn(3, 128), None)
        assert torch.allclose(code, encoder(points, points.new_zeros(3, 0), None), atol=1e-5)
        expected = decoder(queries, torch.zeros(3, 32), code)
        assert torch.allclose(network.decoder(queries, torch.randn(3, 32), code), expected, atol=1e-5)
        # Group & align hands over the points in the box's own frame, as the oracle saw them.
        scene = torch.rand(1, 3000, 3) * 2 - 1
        box = torch.tensor([[[0.1, -0.2, 0.0, 0.9, 0.5, 0.8, 0.6]]])
        aligned, index = network.group_align(scene, box)
    np.testing.assert_allclose(aligned[0, 0].numpy(), scene_to_canonical(scene[0, index[0, 0]].numpy(), box[0, 0].numpy()),
                               atol=1e-5)
    # The rest is the network's own.
    shipped = load_weights(DEFAULT_WEIGHTS).state_dict()
    for name, value in network.state_dict().items():
        if name.startswith(("detector.", "denoiser.", "latent_encoder.", "box_refiner.")):
            assert torch.equal(value, shipped[name]), name


def test_an_oracle_of_other_sizes_and_an_existing_output_are_refused(tmp_path):
    config = load_weights(DEFAULT_WEIGHTS).config
    oracle = _oracle(config)
    oracle.pop("modules")
    torch.save({**oracle, "width": oracle["width"] * 2}, tmp_path / "wide.pt")
    command = [sys.executable, str(SCRIPT), "--weights", str(DEFAULT_WEIGHTS), "--oracle", str(tmp_path / "wide.pt"),
               "--out", str(tmp_path / "init.safetensors")]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 2 and "do not match" in result.stderr and "Traceback" not in result.stderr
    (tmp_path / "init.safetensors").write_text("mine")
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 2 and "exists" in result.stderr
    assert (tmp_path / "init.safetensors").read_text() == "mine"


def test_a_file_that_is_no_oracle_gets_a_one_line_error(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    result = subprocess.run([sys.executable, str(SCRIPT), "--weights", str(DEFAULT_WEIGHTS), "--oracle",
                             str(tmp_path / "junk.pt"), "--out", str(tmp_path / "init.safetensors")],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "Traceback" not in result.stderr and "--oracle" in result.stderr
    assert not (tmp_path / "init.safetensors").exists()
