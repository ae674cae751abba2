"""Regenerate the controller table from a ``mrinav bench controllers`` JSON.

Usage: python experiments/controller_table.py BENCH.json [--readme README.md]

Prints the Markdown table (:func:`mrinav.bench.controllers.markdown_table`) and, with
``--readme``, replaces the text between the lines ``<!-- controller-table:start -->`` and
``<!-- controller-table:end -->`` of that file with it (the markers must exist; nothing
else in the file changes). Also prints one line per rung with its feasibility explanation.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mrinav.bench.controllers_report import markdown_table

START, END = "<!-- controller-table:start -->", "<!-- controller-table:end -->"


def replace_block(text: str, block: str) -> str:
    """``text`` with the part between the markers replaced by ``block``."""
    i, j = text.find(START), text.find(END)
    if i < 0 or j < i:
        raise SystemExit(f"markers {START} … {END} not found")
    return text[:i + len(START)] + "\n" + block + text[j:]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", help="output of mrinav bench controllers --json")
    ap.add_argument("--readme", default=None, help="file whose marked block is replaced")
    args = ap.parse_args()
    data = json.loads(Path(args.json).read_text())
    table = markdown_table(data)
    prot = data.get("protocol", {})
    note = (f"\n{prot.get('episodes', '?')} episodes per cell; {prot.get('seed_rule', '')}; "
            f"wall time {data.get('wall_s', float('nan')):.0f} s.\n")
    block = table + note
    sys.stdout.write(block)
    for s in data["scenarios"]:
        print(f"- {s['name']}: {s['explanation']}")
    if args.readme:
        p = Path(args.readme)
        p.write_text(replace_block(p.read_text(), block))
        print(f"updated {p}")


if __name__ == "__main__":
    main()
