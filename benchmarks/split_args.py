"""Command-line arguments shared by the benchmarks that measure weights files on rooms of a split."""

from __future__ import annotations

from rfdnet.errors import ArgumentParser


def split_parser(description: str, max_scenes: int, out: str, many_weights: bool = True) -> ArgumentParser:
    """A parser with --weights (repeatable when many_weights), --data, --split (default val),
    --max-scenes and --out, with the given defaults."""
    parser = ArgumentParser(description=description)
    parser.add_argument("--weights", action="append" if many_weights else "store", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--max-scenes", type=int, default=max_scenes)
    parser.add_argument("--out", default=out)
    return parser
