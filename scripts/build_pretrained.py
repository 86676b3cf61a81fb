"""Build the verifier shipped as ``pretrained:kitti``, bit for bit.

    python scripts/build_pretrained.py            # write valid_sklearn/datasets/data/...
    python scripts/build_pretrained.py --check    # rebuild aside, compare with the shipped

Trained on the package's embedded KITTI val copy (``load_kitti_val``), on the frames of
``val_half_a.txt`` only (``--split``; default ``../shared/kitti/splits/val_half_a.txt``):
the three LiDAR detectors x the two cameras, each camera as the one camera ``'camera'``
(:func:`valid_sklearn.pretrained.fit_label_free`, seed 0, one thread).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "valid_sklearn" / "datasets" / "data" / "pretrained_kitti.skops"
SPLIT = ROOT.parent / "shared" / "kitti" / "splits" / "val_half_a.txt"


def build(path: Path, split: Path) -> None:
    from valid_sklearn.datasets import load_kitti_val
    from valid_sklearn.io import read_frame_list
    from valid_sklearn.pretrained import fit_label_free

    data = load_kitti_val()
    frames = read_frame_list(split)
    model = fit_label_free(
        data.lidar, data.cameras, data.ground_truth, data.image_sizes, frames, random_state=0
    )
    model.save(path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--split", type=Path, default=SPLIT, help="the training frames")
    parser.add_argument("--check", action="store_true", help="compare with the shipped file")
    args = parser.parse_args()
    if not args.check:
        build(TARGET, args.split)
        print(f"wrote {TARGET} ({TARGET.stat().st_size} bytes)")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp) / TARGET.name
        build(fresh, args.split)
        same = fresh.read_bytes() == TARGET.read_bytes()
    print(f"{TARGET.name}: {'identical' if same else 'DIFFERS from the rebuild'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
