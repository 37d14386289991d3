"""A network whose shape encoder and decoder start from ones trained on oracle inputs.

    python tools/oracle_shape_init.py --weights W --oracle ORACLE.pt --out INIT.safetensors [--force]

`tools/decoder_capacity.py --save ORACLE.pt` trains an encoder (points only) and a decoder
(z = 0) on ground-truth objects in a box's frame. This writes a copy of the network in `--weights`
with those two put in, for `rfdnet train --stage completion --init INIT.safetensors`:
- the encoder's first layer takes the oracle's weights on the xyz columns and zeros on the proposal
  feature's, so it starts as the points-only encoder and the feature's use is learned from there;
- the decoder is the oracle's, its z input layer zeroed (the oracle never saw a z other than 0,
  so its weights there are untrained);
- group & align's (ΔR, Δc) layer is zeroed, so the points arrive in the proposal box's own frame,
  the frame the oracle was trained in.
The detector, the denoiser, the latent encoder and the box refiner stay the network's; the denoiser
then has to relearn its input frame, which the completion stage's segmentation loss does.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import torch

from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.fileio import check_output_file
from rfdnet.weights import load_weights, read_metadata, save_weights


def transplant(network: torch.nn.Module, oracle: dict) -> None:
    """Put the oracle's encoder and decoder state dicts into `network` (an RfDNet), in place."""
    sc = network.config.shape
    expected = (sc.code_dim, sc.encoder_hidden, sc.decoder_width)
    if (oracle["code_dim"], oracle["encoder_hidden"], oracle["width"]) != expected:
        raise InputError(f"--oracle: code {oracle['code_dim']}, encoder hidden {oracle['encoder_hidden']}, decoder "
                         f"width {oracle['width']} do not match the network's {expected}")
    fc_in = torch.zeros_like(network.encoder.fc_in.weight)  # (2h, 3 + D_p): xyz columns first
    fc_in[:, :3] = oracle["encoder"]["fc_in.weight"]
    network.encoder.load_state_dict({**oracle["encoder"], "fc_in.weight": fc_in})
    fc_z = torch.zeros_like(oracle["decoder"]["fc_z.weight"])
    network.decoder.load_state_dict({**oracle["decoder"], "fc_z.weight": fc_z})
    with torch.no_grad():
        network.group_align.mlp2[-1].weight.zero_()
        network.group_align.mlp2[-1].bias.zero_()


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True, help="the network to start from (.safetensors)")
    parser.add_argument("--oracle", required=True, help="tools/decoder_capacity.py --save output")
    parser.add_argument("--out", required=True)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    for path in (args.weights, args.oracle):
        if not Path(path).is_file():
            raise InputError(f"{path}: no such file")
    check_output_file(args.out, args.force)
    network = load_weights(args.weights)
    try:
        oracle = torch.load(args.oracle, weights_only=True)
        transplant(network, oracle)
    except (RuntimeError, KeyError, pickle.UnpicklingError) as exc:
        raise InputError(f"--oracle {args.oracle}: not a decoder_capacity.py --save file of this network's "
                         f"sizes ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    save_weights(args.out, network, stages=read_metadata(args.weights)["stages"])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
