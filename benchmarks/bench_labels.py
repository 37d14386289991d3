"""Sweet Home 3D labels: the importer's name rule against labels a person gave every piece.

    python benchmarks/bench_labels.py --catalogs /usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f \
        /usr/share/sweethome3d/furniture/BlendSwap-CC-BY.sh3f [--out docs/results/labels.md]

benchmarks/labels/blendswap.csv holds the reviewed label of each piece of the two BlendSwap
catalogues (the ones this project trains on; the package's other catalogues stay held out): its
name, category, tags and size read, one of the 8 classes or "other" (background, a distractor).
The page is the confusion of `rfdnet.data.shapes.sweethome3d.piece_class` against that table and
every piece where they differ.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from _common import publish

from rfdnet.classes import CLASS_NAMES
from rfdnet.data.shapes.sweethome3d import piece_class, read_catalog, read_label_table
from rfdnet.errors import ArgumentParser, InputError, run_script

TABLE = Path(__file__).with_name("labels") / "blendswap.csv"
LABELS = (*CLASS_NAMES, "other")


def reviewed_labels(path: Path = TABLE) -> dict[tuple[str, int], str]:
    """(catalogue stem, piece index) -> reviewed label name, from the table (the one `rfdnet shapes
    import --labels` reads)."""
    return {key: CLASS_NAMES[k] if k >= 0 else "other" for key, k in read_label_table(path).items()}


def main() -> None:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--catalogs", nargs="+", required=True, help="the .sh3f catalogues of the table")
    parser.add_argument("--out", default=None, help="markdown page to write (default: print it)")
    args = parser.parse_args()
    reviewed = reviewed_labels()
    pairs, wrong = Counter(), []
    for catalog in map(Path, args.catalogs):
        if not catalog.is_file():
            raise InputError(f"{catalog}: no such catalogue (Debian: apt-get install sweethome3d-furniture)")
        for piece in read_catalog(catalog):
            key = (catalog.stem, piece.index)
            if key not in reviewed:
                raise InputError(f"{catalog.stem} piece {piece.index} ({piece.name}) is not in {TABLE.name}")
            k = piece_class(piece)
            rule = CLASS_NAMES[k] if k >= 0 else "other"
            pairs[reviewed[key], rule] += 1
            if rule != reviewed[key]:
                wrong.append((catalog.stem, piece.index, piece.name, piece.category, reviewed[key], rule))
    total = sum(pairs.values())
    lines = [
        "# Sweet Home 3D labels: the name rule against a person's",
        "",
        "`python benchmarks/bench_labels.py --catalogs " + " ".join(args.catalogs)
        + (f" --out {args.out}`" if args.out else "`"),
        "",
        f"{total} pieces of {len(args.catalogs)} catalogues; the rule (`piece_class`) agrees with the reviewed "
        f"label (`benchmarks/labels/blendswap.csv`) on {total - len(wrong)}. Rows: the reviewed label; "
        "columns: the rule's. Renders of the imported models per class: `docs/images/cad_gallery.png`.",
        "",
        "| reviewed \\ rule | " + " | ".join(LABELS) + " |",
        "| --- |" + " ---: |" * len(LABELS),
    ]
    for truth in LABELS:
        lines.append(f"| {truth} | " + " | ".join(str(pairs[truth, rule]) or "0" for rule in LABELS) + " |")
    lines += ["", "Pieces the rule labels otherwise: " + ("none." if not wrong else "")]
    lines += [f"- {c} #{i} {name} ({category}): reviewed {truth}, rule {rule}"
              for c, i, name, category, truth, rule in wrong]
    page = "\n".join(lines) + "\n"
    publish(page, args.out, f"{total - len(wrong)} of {total} agree")


if __name__ == "__main__":
    run_script(main)
