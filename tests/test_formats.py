"""COCO results, YOLO text and OpenPCDet pickles: the real shared detections round-trip."""

import json
import os
import pickle

import numpy as np
import pandas as pd
import pytest

from valid_sklearn.io import (
    read_coco_detections,
    read_frame_list_detections,
    read_openpcdet_results,
    read_yolo_detections,
    write_coco_detections,
)
from valid_sklearn.tables import KittiFormatError

COCO_IDS = {"Pedestrian": 1, "Cyclist": 2, "Car": 3}  # COCO's person, bicycle, car
BOX = ["x1", "y1", "x2", "y2"]


def _same(a: pd.DataFrame, b: pd.DataFrame, cols, atol=0.0) -> None:
    a, b = a.reset_index(drop=True), b.reset_index(drop=True)
    assert a["frame"].astype(str).tolist() == b["frame"].astype(str).tolist()
    assert a["type"].tolist() == b["type"].tolist()
    np.testing.assert_allclose(a[cols].to_numpy(), b[cols].to_numpy(), atol=atol, rtol=0)


def test_coco_results_round_trip(tmp_path, fpointnet, val_frames):
    records = [
        {
            "image_id": int(f),
            "category_id": COCO_IDS[t],
            "bbox": [x1, y1, x2 - x1, y2 - y1],
            "score": s,
        }
        for f, t, x1, y1, x2, y2, s in fpointnet[["frame", "type", *BOX, "score"]].itertuples(
            index=False
        )
    ]
    path = tmp_path / "results.json"
    path.write_text(json.dumps(records))
    cats = [{"id": 1, "name": "person"}, {"id": 2, "name": "bicycle"}, {"id": 3, "name": "car"}]
    names = {"person": "Pedestrian", "bicycle": "Cyclist", "car": "Car"}
    got = read_coco_detections(path, categories=cats, class_map=names, frames=val_frames)
    _same(got, fpointnet, [*BOX, "score"])
    assert got["frame"].cat.categories.tolist() == val_frames  # empty frames still known
    # the writer gives the same file back
    out = tmp_path / "written.json"
    write_coco_detections(got, out, categories=COCO_IDS)
    again = read_coco_detections(out, categories=cats, class_map=names, frames=val_frames)
    _same(again, fpointnet, [*BOX, "score"])
    # an images list maps file names to frames
    images = [{"id": i, "file_name": f"{f}.png"} for i, f in enumerate(val_frames)]
    by_index = [dict(r, image_id=val_frames.index(f"{r['image_id']:06d}")) for r in records]
    path.write_text(json.dumps(by_index))
    got = read_coco_detections(path, images=images, categories=cats, class_map=names)
    _same(got, fpointnet, [*BOX, "score"])


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ({"image_id": 1, "category_id": 3, "score": 0.5}, "record 0, field 'bbox': missing"),
        ({"image_id": 1, "category_id": 3, "bbox": [1, 2, 3], "score": 0.5}, "field 'bbox'"),
        ({"image_id": 1, "category_id": 3, "bbox": [1, 2, -3, 4], "score": 0.5}, ">= 0"),
        ({"image_id": 1, "category_id": 3, "bbox": [1, 2, 3, 4], "score": "hi"}, "'score'"),
        ({"image_id": "a.png", "category_id": 3, "bbox": [1, 2, 3, 4], "score": 0.5}, "six-digit"),
        ({"image_id": 1, "category_id": 3, "bbox": [1, 2, True, 4], "score": 0.5}, "'bbox'"),
    ],
)
def test_coco_malformed_records(tmp_path, record, message):
    path = tmp_path / "r.json"
    path.write_text(json.dumps([record]))
    with pytest.raises(KittiFormatError, match=message):
        read_coco_detections(path)
    path.write_text('{"not": "a list"}')
    with pytest.raises(KittiFormatError, match="got a JSON dict; expected a list"):
        read_coco_detections(path)


def test_yolo_round_trip(tmp_path, fpointnet, image_sizes, val_frames):
    sizes = image_sizes.set_index("frame")
    ids = {"Pedestrian": 0, "Cyclist": 1, "Car": 2}
    # YOLO boxes are fractions of the image: clip to it, as YOLO writes them
    clipped = fpointnet.copy()
    w = sizes.loc[clipped["frame"].astype(str), "width"].to_numpy()
    h = sizes.loc[clipped["frame"].astype(str), "height"].to_numpy()
    clipped[["x1", "x2"]] = np.clip(clipped[["x1", "x2"]].to_numpy(), 0, w[:, None])
    clipped[["y1", "y2"]] = np.clip(clipped[["y1", "y2"]].to_numpy(), 0, h[:, None])
    lines = {f: [] for f in val_frames}
    for f, t, x1, y1, x2, y2, s, wi, hi in zip(
        clipped["frame"].astype(str),
        clipped["type"],
        *clipped[BOX].to_numpy().T,
        clipped["score"],
        w,
        h,
    ):
        lines[f].append(
            f"{ids[t]} {float((x1 + x2) / 2 / wi)!r} {float((y1 + y2) / 2 / hi)!r} "
            f"{float((x2 - x1) / wi)!r} {float((y2 - y1) / hi)!r} {float(s)!r}"
        )
    folder = tmp_path / "labels"
    folder.mkdir()
    for f, rows in lines.items():
        (folder / f"{f}.txt").write_text("".join(r + "\n" for r in rows))
    got = read_yolo_detections(folder, image_sizes, {v: k for k, v in ids.items()})
    _same(got, clipped, [*BOX, "score"], atol=1e-9)
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "000001.txt").write_text("2 0.5 0.5 1.5 0.1 0.9\n")
    with pytest.raises(KittiFormatError, match="000001.txt line 1, field 'w': got 1.5"):
        read_yolo_detections(folder, image_sizes, {2: "Car"})
    (folder / "000001.txt").write_text("7 0.5 0.5 0.1 0.1 0.9\n")
    with pytest.raises(KittiFormatError, match="field 'cls': got 7.0; expected a class id"):
        read_yolo_detections(folder, image_sizes, {2: "Car"})
    (folder / "000001.txt").write_text("2 0.5 0.5 0.1 0.1\n")
    with pytest.raises(KittiFormatError, match="got 5 fields; expected 6"):
        read_yolo_detections(folder, image_sizes, {2: "Car"})


@pytest.mark.parametrize("lidar", ["pointgnn", "pointrcnn"])
def test_openpcdet_pickles_round_trip(tmp_path, request, lidar, val_frames):
    table = request.getfixturevalue(lidar)
    # per-frame dicts, every frame (empty ones too), cut from the table in one pass
    frames = table["frame"].cat.categories
    cuts = np.cumsum(np.bincount(table["frame"].cat.codes, minlength=len(frames)))[:-1]
    fields = {
        "name": table["type"].to_numpy(dtype=str),
        "alpha": table["alpha"].to_numpy(),
        "bbox": table[BOX].to_numpy(),
        "dimensions": table[["l", "h", "w"]].to_numpy(),  # OpenPCDet's order
        "location": table[["x", "y", "z"]].to_numpy(),
        "rotation_y": table["ry"].to_numpy(),
        "score": table["score"].to_numpy(),
    }
    assert (np.diff(table["frame"].cat.codes.to_numpy()) >= 0).all()  # frame-sorted
    split = {k: np.split(v, cuts) for k, v in fields.items()}
    entries = [
        {
            "frame_id": str(f),
            "truncated": np.zeros(len(split["name"][i])),
            "occluded": np.zeros(len(split["name"][i])),
            **{k: v[i] for k, v in split.items()},
        }
        for i, f in enumerate(frames)
    ]
    path = tmp_path / "result.pkl"
    path.write_bytes(pickle.dumps(entries))
    got = read_openpcdet_results(path)
    cols = [*BOX, "h", "w", "l", "x", "y", "z", "ry", "alpha", "score"]
    _same(got, table, cols)
    assert got["frame"].cat.categories.tolist() == val_frames  # empty frames kept


def test_mmdetection3d_pickles_read(tmp_path, pointrcnn, val_frames):
    """mmdetection3d's KITTI results as its bbox2result_kitti writes them, saved the way
    mmcv/mmengine dump (pickle protocol 2): sample_idx an int64 array once per box, empty
    for a frame without boxes."""
    frames = val_frames[:40]
    table = pointrcnn[pointrcnn["frame"].isin(frames[:30])]
    entries = []
    for f in frames:
        rows = table[table["frame"] == f]
        n = len(rows)
        entries.append(
            {
                "name": rows["type"].to_numpy(dtype=str),
                "truncated": np.zeros(n),
                "occluded": np.zeros(n),
                "alpha": rows["alpha"].to_numpy(),
                "bbox": rows[BOX].to_numpy().reshape(n, 4),
                "dimensions": rows[["l", "h", "w"]].to_numpy().reshape(n, 3),
                "location": rows[["x", "y", "z"]].to_numpy().reshape(n, 3),
                "rotation_y": rows["ry"].to_numpy(),
                "score": rows["score"].to_numpy(),
                "sample_idx": np.array([int(f)] * n, dtype=np.int64),
            }
        )
    path = tmp_path / "results.pkl"
    path.write_bytes(pickle.dumps(entries, protocol=2))
    assert b"_codecs" in path.read_bytes()  # what made these files unreadable before
    got = read_openpcdet_results(path)
    cols = [*BOX, "h", "w", "l", "x", "y", "z", "ry", "alpha", "score"]
    _same(got, table, cols)
    assert got.attrs["unnamed_empty_frames"] == 10  # the 10 frames without a box
    entries[3]["sample_idx"] = np.array([1, 2] + [3] * (len(entries[3]["name"]) - 2))
    path.write_bytes(pickle.dumps(entries, protocol=2))
    with pytest.raises(KittiFormatError, match="entry 3, field 'sample_idx': got several"):
        read_openpcdet_results(path)
    entries[3]["sample_idx"] = entries[2]["sample_idx"][:1].repeat(len(entries[3]["name"]))
    path.write_bytes(pickle.dumps(entries, protocol=2))
    with pytest.raises(KittiFormatError, match="entry 3, field 'frame_id': frame .* again"):
        read_openpcdet_results(path)


def test_openpcdet_pickles_cannot_make_the_reader_allocate(tmp_path):
    """Sizes a file declares but cannot hold, object arrays and nested lists are refused
    before any memory is spent on them."""
    from numpy._core.multiarray import _reconstruct

    class Huge:  # a 10,000,000 x 50 float array declared in a few hundred bytes
        def __reduce__(self):
            return (_reconstruct, (np.ndarray, (10_000_000, 50), np.dtype("f8")))

    path = tmp_path / "huge.pkl"
    path.write_bytes(pickle.dumps([{"frame_id": "000001", "name": Huge()}]))
    assert path.stat().st_size < 400
    with pytest.raises(KittiFormatError, match=r"refused numpy _reconstruct of shape"):
        read_openpcdet_results(path)
    two = {k: np.zeros((2, 3)) for k in ("dimensions", "location")}
    two.update(bbox=np.zeros((2, 4)), rotation_y=np.zeros(2), score=np.ones(2))
    path.write_bytes(pickle.dumps([dict(two, frame_id="000001", name=np.array([None, "Car"]))]))
    with pytest.raises(KittiFormatError, match=r"field 'name': holds a NoneType; expected class"):
        read_openpcdet_results(path)
    shared = [0.0] * 4
    for _ in range(30):  # 2**30 numbers as an array, 1.4 KB as a pickle
        shared = [shared, shared]
    entry = {k: np.zeros((1, 3)) for k in ("dimensions", "location")}
    entry.update(
        frame_id="000001",
        name=np.array(["Car"]),
        rotation_y=np.zeros(1),
        score=np.ones(1),
        bbox=shared,
    )
    path.write_bytes(pickle.dumps([entry]))
    assert path.stat().st_size < 2000
    with pytest.raises(KittiFormatError, match="field 'bbox': got a list; expected a numpy"):
        read_openpcdet_results(path)


def _entries(table, n_frames=40):
    """Per-frame dicts the way OpenPCDet writes them, from a real box table."""
    out = []
    for f, rows in list(table.groupby("frame", observed=False))[:n_frames]:
        out.append(
            {
                "frame_id": str(f),
                "name": rows["type"].to_numpy(),  # pandas: an object array of str
                "bbox": rows[BOX].to_numpy(),
                "dimensions": rows[["l", "h", "w"]].to_numpy(),
                "location": rows[["x", "y", "z"]].to_numpy(),
                "rotation_y": rows["ry"].to_numpy(),
                "alpha": rows["alpha"].to_numpy(),
                "score": rows["score"].to_numpy(),
            }
        )
    return out


def test_openpcdet_pickles_of_newer_pythons_and_pandas_arrays(tmp_path, pointrcnn):
    """Protocol 5 (numpy's arrays through ``_frombuffer``) and class names as pandas gives
    them (object arrays of str) read the same boxes as protocol 2."""
    entries = _entries(pointrcnn)
    assert entries[0]["name"].dtype == object
    got = {}
    for protocol in (2, 4, 5):
        path = tmp_path / f"p{protocol}.pkl"
        path.write_bytes(pickle.dumps(entries, protocol=protocol))
        got[protocol] = read_openpcdet_results(path)
    pd.testing.assert_frame_equal(got[5], got[2])
    pd.testing.assert_frame_equal(got[4], got[2])
    assert len(got[2]) == sum(len(e["name"]) for e in entries)


def test_openpcdet_pickles_that_multiply_or_hide_are_refused(tmp_path, pointrcnn):
    """What the memo can multiply, a second pickle behind the first, a constructor asked
    for gigabytes, a frame id nested 200,000 deep, an empty list: one line each, in bounded
    memory."""
    import _codecs
    import resource
    import struct

    path = tmp_path / "r.pkl"

    def refused(data: bytes, match: str):
        path.write_bytes(data)
        with pytest.raises(KittiFormatError, match=match):
            read_openpcdet_results(path)

    entries = _entries(pointrcnn, 2)
    refused(pickle.dumps(entries) + pickle.dumps(entries), r"bytes after the pickle's end")
    refused(pickle.dumps([]), "an empty list; expected one entry per frame")
    box = dict(entries[0], **{k: np.repeat(v[:1], 10_000, axis=0) for k, v in entries[0].items()
                              if k != "frame_id"})  # fmt: skip
    shared = [dict(box, frame_id=f"{i:06d}") for i in range(100)]  # one array, 100 frames
    refused(pickle.dumps(shared, protocol=2), r"1000000 boxes in \d+ bytes.*share arrays")

    class Declared:  # numpy.ndarray((10**7, 60)) from 150 bytes: 4.8 GB on the file's word
        def __reduce__(self):
            return (np.ndarray, ((10_000_000, 60), np.dtype("f8")))

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    refused(pickle.dumps([{"frame_id": "000001", "name": Declared()}]), "4800000000 bytes")
    text = "a" * 2_000_000

    class Encoded:  # one 2 MB string encoded 300 times through the memo
        def __reduce__(self):
            return (_codecs.encode, (text, "latin1"))

    refused(pickle.dumps([Encoded() for _ in range(300)], protocol=2), "more bytes than the")
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert grown < 200 * 1024  # kB: neither 4.8 GB nor 600 MB was ever allocated
    raw = pickle.dumps([dict(entries[0], frame_id="PLACEHOLDERID")], protocol=2)
    token = b"X" + struct.pack("<I", 13) + b"PLACEHOLDERID"
    deep = b"(" * 200_000 + b"X" + struct.pack("<I", 6) + b"000001" + b"l" * 200_000
    assert token in raw
    refused(raw.replace(token, deep), "field 'frame_id': got a list; expected a six-digit")


def test_openpcdet_reads_the_real_ted_s_pickle(ted_s, val_frames):
    # the paper's detector as OpenPCDet wrote it: 3769 frame dicts, 209 of them empty
    assert len(ted_s) == 18462 and set(ted_s["type"]) == {"Car"}
    assert ted_s["frame"].cat.categories.tolist() == val_frames
    per_frame = ted_s.groupby("frame", observed=False).size()
    assert (per_frame == 0).sum() == 209
    # OpenPCDet's (l, h, w) became KITTI's h, w, l: a car is long, then wide, then tall
    h, w, l = (ted_s[c].median() for c in ("h", "w", "l"))
    assert 1.4 < h < 1.7 and 1.5 < w < 1.8 and 3.6 < l < 4.4
    assert ted_s["score"].between(0.25, 1.0).all()  # the model's SCORE_THRESH


def test_openpcdet_refuses_code_and_malformed_entries(tmp_path):
    sentinel = tmp_path / "owned"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {sentinel}",))

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps([{"frame_id": "000001", "name": Payload()}]))
    with pytest.raises(KittiFormatError, match="refused global (posix|os).system"):
        read_openpcdet_results(path)
    assert not sentinel.exists()
    good = {
        "frame_id": "000001",
        "name": np.array(["Car"]),
        "bbox": np.array([[1.0, 2.0, 3.0, 4.0]]),
        "dimensions": np.array([[3.9, 1.5, 1.6]]),
        "location": np.array([[1.0, 1.7, 20.0]]),
        "rotation_y": np.array([0.3]),
        "score": np.array([0.9, 0.8]),
    }
    path.write_bytes(pickle.dumps([good]))
    with pytest.raises(KittiFormatError, match=r"entry 0, field 'score': got shape \(2,\)"):
        read_openpcdet_results(path)
    path.write_bytes(pickle.dumps([{k: v for k, v in good.items() if k != "bbox"}]))
    with pytest.raises(KittiFormatError, match="entry 0, field 'bbox': missing"):
        read_openpcdet_results(path)
    import codecs

    class Rot13:
        def __reduce__(self):
            return (codecs.encode, ("abc", "rot13"))

    path.write_bytes(pickle.dumps([{"frame_id": "000001", "name": Rot13()}], protocol=2))
    with pytest.raises(KittiFormatError, match="refused _codecs.encode with encoding 'rot13'"):
        read_openpcdet_results(path)
    path.write_bytes(pickle.dumps([dict(good, frame_id="12", score=np.array([0.9]))]))
    with pytest.raises(KittiFormatError, match="field 'frame_id': got '12'"):
        read_openpcdet_results(path)


def test_cli_reads_every_format(tmp_path, pointgnn, fpointnet, val_frames, capsys):
    from conftest import KITTI
    from valid_sklearn.cli import main
    from valid_sklearn.io import read_kitti_detections

    frames = val_frames[:300]
    split = tmp_path / "part.txt"
    split.write_text("\n".join(frames))
    coco = tmp_path / "rgb.json"
    cam = fpointnet[fpointnet["frame"].isin(frames)]
    write_coco_detections(cam, coco, categories=COCO_IDS)
    lidar = pointgnn[pointgnn["frame"].isin(frames)]
    entries = [
        {
            "frame_id": str(f),
            "name": rows["type"].to_numpy(dtype=str),
            "alpha": rows["alpha"].to_numpy(),
            "bbox": rows[BOX].to_numpy(),
            "dimensions": rows[["l", "h", "w"]].to_numpy(),
            "location": rows[["x", "y", "z"]].to_numpy(),
            "rotation_y": rows["ry"].to_numpy(),
            "score": rows["score"].to_numpy(),
        }
        # every requested frame has an entry, as OpenPCDet writes them (empty ones too)
        for f, rows in ((f, lidar[lidar["frame"] == f].reset_index(drop=True)) for f in frames)
    ]
    pkl = tmp_path / "result.pkl"
    pkl.write_bytes(pickle.dumps(entries))
    common = ["--image-sizes", str(KITTI / "image_sizes.txt"), "--frames", str(split)]
    outs = []
    for lidar_spec, cam_spec in (
        (
            str(KITTI / "lidar" / "pointgnn_val.tar.gz"),
            str(KITTI / "camera" / "fpointnet_rgb_val.txt.gz"),
        ),
        (f"openpcdet:{pkl}", f"coco:{coco}"),
    ):
        model, out = tmp_path / f"m{len(outs)}.skops", tmp_path / f"out{len(outs)}"
        fmt = [] if cam_spec.startswith("/") else ["--class-map", "1=Pedestrian,2=Cyclist,3=Car"]
        argv = ["--lidar", lidar_spec, "--camera", f"rgb={cam_spec}", *fmt, *common]
        assert (
            main(
                [
                    "fit",
                    *argv,
                    "--gt",
                    str(KITTI / "label_2.tar.gz"),
                    "--model",
                    str(model),
                    "--verifier",
                    "mlp",
                    "--epochs",
                    "3",
                    "--max-tp-loss",
                    "0",
                ]
            )
            == 0
        )
        assert main(["verify", "--model", str(model), *argv, "--out", str(out)]) == 0
        outs.append(read_kitti_detections(out))
    capsys.readouterr()
    pd.testing.assert_frame_equal(outs[0], outs[1])  # the same boxes, the same verdicts


def test_yolo_image_sizes_are_checked_like_every_size(tmp_path):
    folder = tmp_path / "labels"
    folder.mkdir()
    (folder / "000001.txt").write_text("2 0.5 0.5 0.1 0.1 0.9\n")
    sizes = pd.DataFrame({"frame": ["000001"], "width": [0], "height": [375]})
    with pytest.raises(KittiFormatError, match="field 'width': got 0; expected a whole number"):
        read_yolo_detections(folder, sizes, {2: "Car"})
    with pytest.raises(KittiFormatError, match="missing column 'width'"):
        read_yolo_detections(folder, sizes.drop(columns="width"), {2: "Car"})
    twice = pd.DataFrame({"frame": ["000001"] * 2, "width": 1242, "height": 375})
    with pytest.raises(KittiFormatError, match="frame '000001' again; expected one size"):
        read_yolo_detections(folder, twice, {2: "Car"})


def test_coco_images_with_odd_or_shared_ids_and_special_files(tmp_path, fpointnet):
    """An unhashable image id, two file names under one id, a pipe or a device as the file:
    one line each, naming the record and field."""
    import os

    path = tmp_path / "det.json"
    write_coco_detections(fpointnet[fpointnet["frame"].isin(["000001", "000002"])], path)
    cases = [
        ([{"id": [5], "file_name": "000001.png"}], r"images\[0\], field 'id': got a list"),
        (
            [{"id": 1, "file_name": "000001.png"}, {"id": 1, "file_name": "000002.png"}],
            r"images\[1\], field 'id': 1 again \(also '000001'\)",
        ),
    ]
    for images, match in cases:
        with pytest.raises(KittiFormatError, match=match):
            read_coco_detections(path, images=images)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    for special, reader in ((fifo, read_coco_detections), ("/dev/zero", read_openpcdet_results)):
        with pytest.raises(KittiFormatError, match="a pipe or device, not a regular file"):
            reader(special)
    with pytest.raises(KittiFormatError, match="a pipe or device, not a regular file"):
        read_frame_list_detections("/dev/zero")
