"""Build the embedded KITTI val copy in ``valid_sklearn/datasets/data/`` from ``../shared/kitti``.

The files keep their original formats so that the package's own readers load them:
    python scripts/make_kitti_val.py [--shared ../shared/kitti]
YOLO candidates are floored at score 0.01 (the floor of the Frustum-PointNets list); that keeps
the package small (1.9 MB -> 0.4 MB) and drops only boxes that no threshold uses. The TED-S
result pickle is stored gzip-compressed (3.7 MB -> 1.5 MB), byte for byte inside.
"""

from __future__ import annotations

import argparse
import gzip
import io
import shutil
import tarfile
from pathlib import Path

YOLO_MIN_SCORE = 0.01
OUT = Path(__file__).resolve().parents[1] / "valid_sklearn" / "datasets" / "data"


def _members(archive: Path) -> dict[str, bytes]:
    with tarfile.open(archive, "r|*") as tf:
        return {Path(m.name).name: tf.extractfile(m).read() for m in tf if m.isfile()}


def _write_tar(path: Path, folder: str, files: dict[str, bytes]) -> None:
    """A reproducible .tar.gz: sorted members, zero mtimes."""
    with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as gz:
        with tarfile.open(fileobj=gz, mode="w", format=tarfile.USTAR_FORMAT) as tf:
            for name in sorted(files):
                info = tarfile.TarInfo(f"{folder}/{name}")
                info.size, info.mtime = len(files[name]), 0
                tf.addfile(info, io.BytesIO(files[name]))


def _keep_scores(text: bytes, floor: float) -> bytes:
    lines = text.splitlines(keepends=True)
    return b"".join(ln for ln in lines if ln.strip() and float(ln.split()[-1]) >= floor)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--shared", type=Path, default=Path("../shared/kitti"))
    args = parser.parse_args()
    src: Path = args.shared
    val = (src / "splits" / "val.txt").read_text().split()
    OUT.mkdir(parents=True, exist_ok=True)

    labels = _members(src / "label_2.tar.gz")
    _write_tar(
        OUT / "label_2_val.tar.gz", "label_2", {f"{f}.txt": labels[f"{f}.txt"] for f in val}
    )
    for lidar in ("pointgnn_val.tar.gz", "pointrcnn_val.tar.gz"):
        shutil.copyfile(src / "lidar" / lidar, OUT / lidar)
    shutil.copyfile(src / "camera" / "fpointnet_rgb_val.txt.gz", OUT / "fpointnet_rgb_val.txt.gz")
    with gzip.GzipFile(OUT / "ted_s_val.pkl.gz", "wb", mtime=0) as gz:
        gz.write((src / "lidar" / "ted_s_val.pkl").read_bytes())
    yolo = _members(src / "camera" / "yolo_2d.tar.gz")
    _write_tar(
        OUT / "yolo_2d_val.tar.gz",
        "d2_detection_data",
        {f"{f}.txt": _keep_scores(yolo[f"{f}.txt"], YOLO_MIN_SCORE) for f in val},
    )
    sizes = {ln.split()[0]: ln for ln in (src / "image_sizes.txt").read_text().splitlines()}
    with gzip.GzipFile(OUT / "image_sizes_val.txt.gz", "wb", mtime=0) as gz:
        gz.write(("\n".join(sizes[f] for f in val) + "\n").encode())
    with gzip.GzipFile(OUT / "kitti_image_sizes.txt.gz", "wb", mtime=0) as gz:
        gz.write((src / "image_sizes.txt").read_bytes())  # all 7481 training frames
    (OUT / "val.txt").write_text("\n".join(val) + "\n")
    for p in sorted(OUT.iterdir()):
        print(f"{p.name:32s} {p.stat().st_size / 1e6:6.2f} MB")


if __name__ == "__main__":
    main()
