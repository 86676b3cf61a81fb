"""COCO-style detection results JSON: ``[{"image_id", "category_id", "bbox", "score"}, ...]``.

What ultralytics, detectron2, mmdetection and GroundingDINO's scripts write. ``bbox`` is
``[x, y, width, height]`` in pixels.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from numbers import Real
from pathlib import Path

import numpy as np
import pandas as pd

from .._atomic import atomic_file
from ..tables import (
    COLUMNS,
    KittiFormatError,
    check_rows,
    empty_table,
    frame_id,
    is_frame_id,
    validate_table,
)
from ._archive import read_regular

__all__ = ["read_coco_detections", "write_coco_detections"]


def _number(value) -> bool:
    """A real number a float holds (JSON's 10**400 is an int no float can be)."""
    if not isinstance(value, Real) or isinstance(value, bool):
        return False
    try:
        return bool(np.isfinite(float(value)))
    except OverflowError:
        return False


def _id(value) -> bool:
    """An id JSON can key by: an integer or a string."""
    return isinstance(value, int | str) and not isinstance(value, bool)


def _image_frames(images, path: Path) -> dict:
    """image id -> six-digit frame: a mapping, or a COCO ``images`` list (file name stems)."""
    if images is None:
        return {}
    if isinstance(images, Mapping):
        return {k: str(v) for k, v in images.items()}
    out = {}
    for i, img in enumerate(images):
        if not isinstance(img, Mapping) or "id" not in img or "file_name" not in img:
            raise KittiFormatError(
                f"{path} images[{i}]: got a {type(img).__name__}; expected "
                "{'id': ..., 'file_name': ...}"
            )
        key = img["id"]
        if isinstance(key, bool) or not isinstance(key, int | str):
            raise KittiFormatError(
                f"{path} images[{i}], field 'id': got a {type(key).__name__}; expected an "
                "integer or string id"
            )
        if key in out:  # two files under one id: every detection of it would go to one
            raise KittiFormatError(
                f"{path} images[{i}], field 'id': {key!r} again (also "
                f"{out[key]!r}); expected one file name per image id"
            )
        out[key] = Path(str(img["file_name"])).stem
    return out


def _category_names(categories, path: Path) -> dict:
    if categories is None:
        return {}
    if isinstance(categories, Mapping):
        return {k: str(v) for k, v in categories.items()}
    out = {}
    for i, cat in enumerate(categories):
        if not isinstance(cat, Mapping) or "id" not in cat or "name" not in cat:
            raise KittiFormatError(
                f"{path} categories[{i}]: got {cat!r}; expected {{'id': ..., 'name': ...}}"
            )
        out[cat["id"]] = str(cat["name"])
    return out


def read_coco_detections(
    path,
    images=None,
    categories=None,
    class_map: Mapping[str, str] | None = None,
    frames=None,
) -> pd.DataFrame:
    """Read COCO-style detection results as a 2D box table.

    Parameters
    ----------
    path : str or path-like
        The results JSON: a list of ``{"image_id", "category_id", "bbox": [x, y, w, h],
        "score"}`` records.
    images : list of dict or mapping, default=None
        ``image_id`` -> frame: COCO's ``images`` list (the frame is the file name's stem,
        ``000123.png`` -> ``000123``) or a mapping. ``None``: integer ids are frame numbers.
    categories : list of dict or mapping, default=None
        ``category_id`` -> class name: COCO's ``categories`` list or a mapping. ``None``:
        each record's ``category_name`` where it has one (as
        :func:`write_coco_detections` writes), else the id itself, as text.
    class_map : mapping of str to str, default=None
        Renames classes, e.g. ``{"car": "Car", "truck": "Car", "person": "Pedestrian",
        "bicycle": "Cyclist"}`` for a general or open-vocabulary detector; names not in it
        are kept as they are (they match no LiDAR class, nothing is dropped).
    frames : iterable of str, default=None
        The frames the results cover, those without a detection included.

    Returns
    -------
    table : DataFrame
        The box-table schema, one row per record in file order, NaN 3D fields.

    Raises
    ------
    KittiFormatError
        For a file that is not a JSON list, or a record without one of the four fields, a
        ``bbox`` that is not four numbers with non-negative width and height, a score that
        is not a number, or an image id without a six-digit frame; the message names the
        file, the record and the field.

    Examples
    --------
    >>> import json, tempfile, pathlib
    >>> from valid_sklearn.io import read_coco_detections
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "results.json"
    >>> _ = f.write_text(json.dumps([{"image_id": 7, "category_id": 3,
    ...                               "bbox": [10, 20, 30, 40], "score": 0.9}]))
    >>> read_coco_detections(f, categories={3: "car"}, class_map={"car": "Car"})[
    ...     ["frame", "type", "x1", "y1", "x2", "y2", "score"]]
        frame type    x1    y1    x2    y2  score
    0  000007  Car  10.0  20.0  40.0  60.0    0.9
    """
    path = Path(path)
    try:
        records = json.loads(read_regular(path, "a COCO results JSON file"))
    except (OSError, ValueError, RecursionError) as exc:
        raise KittiFormatError(
            f"{path}: not readable JSON ({exc}); expected a results list"
        ) from exc
    if not isinstance(records, list):
        raise KittiFormatError(
            f"{path}: got a JSON {type(records).__name__}; expected a list of detection records"
        )
    to_frame, to_name = _image_frames(images, path), _category_names(categories, path)
    class_map = dict(class_map or {})
    rows = []
    for i, rec in enumerate(records):
        where = f"{path} record {i}"
        if not isinstance(rec, Mapping):
            raise KittiFormatError(f"{where}: got {rec!r}; expected a JSON object")
        for field in ("image_id", "category_id", "bbox", "score"):
            if field not in rec:
                raise KittiFormatError(f"{where}, field '{field}': missing; expected it present")
        bbox = rec["bbox"]
        if not (isinstance(bbox, list) and len(bbox) == 4 and all(map(_number, bbox))):
            raise KittiFormatError(
                f"{where}, field 'bbox': got {bbox!r}; expected [x, y, width, height] numbers"
            )
        if bbox[2] < 0 or bbox[3] < 0:
            raise KittiFormatError(
                f"{where}, field 'bbox': got {bbox!r}; expected width and height >= 0"
            )
        for field in ("image_id", "category_id"):
            if not _id(rec[field]):
                raise KittiFormatError(
                    f"{where}, field '{field}': got {rec[field]!r}; expected an integer or "
                    "string id"
                )
        if not _number(rec["score"]):
            raise KittiFormatError(
                f"{where}, field 'score': got {rec['score']!r}; expected a number"
            )
        image = rec["image_id"]
        frame = to_frame.get(image)
        if frame is None:
            frame = frame_id(int(image)) if isinstance(image, int) and 0 <= image < 10**6 else None
        if frame is None or not is_frame_id(frame):
            raise KittiFormatError(
                f"{where}, field 'image_id': got {image!r}; expected an id with a six-digit "
                "frame (an images list or mapping, or integer frame numbers)"
            )
        name = to_name.get(rec["category_id"])
        if name is None:  # the package's own files name their classes
            own = rec.get("category_name")
            name = own if isinstance(own, str) and own else str(rec["category_id"])
        x, y, w, h = map(float, bbox)
        rows.append((frame, class_map.get(name, name), x, y, x + w, y + h, float(rec["score"])))
    table = pd.DataFrame(rows, columns=["frame", "type", "x1", "y1", "x2", "y2", "score"])
    known = sorted({str(f) for f in frames}) if frames is not None else sorted(set(table["frame"]))
    if not len(table):
        return empty_table(known)
    outside = sorted(set(table["frame"]) - set(known))
    if outside:  # frames asked for: records of other frames are out of scope on purpose
        table = table[table["frame"].isin(known)].reset_index(drop=True)
    table["frame"] = pd.Categorical(table["frame"], categories=known)
    return check_rows(
        table,
        require_score=True,
        name=str(path),
        where=lambda pos: f"{path} record {pos}",
    )[list(COLUMNS)]


def write_coco_detections(
    table: pd.DataFrame,
    path,
    categories: Mapping[str, int] | None = None,
    image_ids: Mapping[str, int] | None = None,
) -> None:
    """Write a box table as COCO-style detection results (atomically).

    Parameters
    ----------
    table : DataFrame
        Detections (box-table schema), e.g. a verified table.
    path : str or path-like
    categories : mapping of str to int, default=None
        Class name -> ``category_id``; ``None``: KITTI's order (Car 1, Pedestrian 2,
        Cyclist 3, others after them alphabetically).
    image_ids : mapping of str to int, default=None
        Frame -> ``image_id``; ``None``: the frame number.

    Examples
    --------
    >>> import json, tempfile, pathlib
    >>> import pandas as pd
    >>> from valid_sklearn.io import read_coco_detections, write_coco_detections
    >>> det = pd.DataFrame({"frame": ["000003"], "type": ["Car"], "x1": [1.5], "y1": [2.0],
    ...                     "x2": [30.25], "y2": [40.0], "score": [0.9]})
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "out.json"
    >>> write_coco_detections(det, f)
    >>> json.loads(f.read_text())
    [{'image_id': 3, 'category_id': 1, 'category_name': 'Car',
      'bbox': [1.5, 2.0, 28.75, 38.0], 'score': 0.9}]
    """
    table = validate_table(table, require_score=True, name="detections")
    names = sorted(set(map(str, table["type"])))
    if categories is None:
        order = ["Car", "Pedestrian", "Cyclist"]
        ranked = order + sorted(n for n in names if n not in order)
        categories = {n: i + 1 for i, n in enumerate(ranked)}
    missing = [n for n in names if n not in categories]
    if missing:
        raise KittiFormatError(
            f"categories: no id for class {missing[0]!r}; expected every class of the table"
        )
    used = {n: categories[n] for n in names}
    if len(set(used.values())) < len(used):
        a, b = next((a, b) for a in used for b in used if a < b and used[a] == used[b])
        raise KittiFormatError(
            f"categories: {a!r} and {b!r} share id {used[a]!r}; expected one id per class"
        )
    frames = table["frame"].astype(str)
    ids = frames.map(image_ids) if image_ids is not None else frames.astype(int)
    if ids.isna().any():
        pos = int(np.flatnonzero(ids.isna().to_numpy())[0])
        raise KittiFormatError(
            f"image_ids: no id for frame {frames.iloc[pos]!r}; expected every frame mapped"
        )
    per_id = pd.Series(frames.to_numpy()).groupby(ids.to_numpy()).nunique()
    if (per_id > 1).any():
        shared = per_id.index[(per_id > 1).to_numpy()][0]
        both = sorted(set(frames[(ids == shared).to_numpy()]))[:2]
        raise KittiFormatError(
            f"image_ids: frames {both[0]!r} and {both[1]!r} share image id {shared!r}; "
            "expected one id per frame"
        )
    box = table[["x1", "y1", "x2", "y2"]].to_numpy()
    records = [
        {
            "image_id": int(i),
            "category_id": int(categories[str(t)]),
            "category_name": str(t),
            "bbox": [float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])],
            "score": float(s),
        }
        for i, t, b, s in zip(ids, table["type"], box, table["score"])
    ]
    with atomic_file(path, "w") as f:
        json.dump(records, f)
