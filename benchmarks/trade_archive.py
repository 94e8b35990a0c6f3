"""Pack committed trade-study rows into the archive that ``gpu_suite.sh``'s FROM="trade=ARCHIVE" unpacks, so that a
fresh GPU machine skips the variants already run and runs only the new ones (``TRADE_VARIANTS``).

    python benchmarks/trade_archive.py docs/results/speed_accuracy_h24_h100_2026-12-22/rows \\
        docs/results/speed_accuracy_h24_h100_2026-12-23/rows --out .gpu/trade_prev.tgz

Each ``ROWS/V.json`` becomes ``SCENE/V/rows.json`` (SCENE: ``--scene``, default h24_th20); a later folder's file
replaces an earlier one's; ``*_before_rerun.json`` files are left out, and so are variants whose rows all failed
or are incomplete (they run again). The HDF5 profiles are not in the repository: analyse the card's results with
``--measured-before`` the committed ``runs.json``.
"""

import argparse
import io
import json
import tarfile
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("rows", nargs="+", type=Path, help="folders of V.json row files, later ones win")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--scene", default="h24_th20")
    a = p.parse_args(argv)
    chosen = {}
    for folder in a.rows:
        for f in sorted(folder.glob("*.json")):
            if f.stem.endswith("_before_rerun"):
                continue
            rows = json.loads(f.read_text())
            if rows and all(r.get("status") == "done" for r in rows):
                chosen[f.stem] = f
            else:
                chosen.pop(f.stem, None)
    from warpgran.paths import atomic_file

    a.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(a.out) as fh, tarfile.open(fileobj=fh, mode="w:gz") as tar:  # never half an archive
        for v, f in sorted(chosen.items()):
            data = f.read_bytes()
            info = tarfile.TarInfo(f"./{a.scene}/{v}/rows.json")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    print(f"trade_archive: {len(chosen)} variants -> {a.out}: {', '.join(sorted(chosen))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
