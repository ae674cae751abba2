"""Copy a `mrinav train` policy into the package data (mrinav/rl/policies/NAME.zip + NAME.json).

Usage: python experiments/ship_policy.py RUN_DIR NAME [--final]

Takes RUN_DIR/best_policy.zip (or policy.zip with --final) and its JSON record (which holds
the exact command, the seed, the hyperparameters and their sources, the library versions,
the validation and the held-out evaluation), adds where it was shipped from, and refuses
files above 1 MB.
"""

import argparse
import json
import shutil
from pathlib import Path

from mrinav.rl.policy import metadata_path, shipped_dir

LIMIT = 1_000_000


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("name")
    ap.add_argument("--final", action="store_true", help="ship policy.zip instead of best_policy.zip")
    a = ap.parse_args()
    src = Path(a.run) / ("policy.zip" if a.final else "best_policy.zip")
    if src.stat().st_size > LIMIT:
        raise SystemExit(f"{src}: {src.stat().st_size} bytes > {LIMIT}")
    meta = json.loads(metadata_path(src).read_text())
    meta["shipped"] = {"name": a.name, "from": str(src), "file": src.name,
                       "note": "best_policy: the best evaluation on the validation seeds 9000+; policy: the final one"}
    dst = shipped_dir() / f"{a.name}.zip"
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    metadata_path(dst).write_text(json.dumps(meta, indent=1) + "\n")
    print(f"{dst} ({dst.stat().st_size} bytes): {meta['training']['command']}")


if __name__ == "__main__":
    main()
