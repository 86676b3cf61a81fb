"""``valid-sklearn stream``: verify frames as they arrive on standard input, one JSON object a
line in and out, each frame written and flushed as soon as it is done.

A record holds one frame's boxes, column by column (the detection table's columns)::

    {"frame": "000008", "image_size": [1242, 375],
     "lidar": {"type": ["Car", "Car"], "x1": [598.1, 712.4], "y1": [...], "x2": [...],
               "y2": [...], "score": [14.2, 0.9], "h": [...], "w": [...], "l": [...],
               "x": [...], "y": [...], "z": [...], "ry": [...]},
     "cameras": {"fpointnet": {"type": ["Car"], "x1": [...], "y1": [...], "x2": [...],
                               "y2": [...], "score": [0.97]}}}

``image_size`` may be left out where the model knows the frame's size (``--image-sizes``).
A box list (``"lidar": [{"type": "Car", "x1": ...}, ...]``) is read too. ``null`` is an
unknown number (KITTI's placeholder). The answer is the frame's LiDAR boxes with
``score`` (the final score), ``score_lidar``, ``p_valid``, ``accepted``, ``distance`` and the
camera evidence, in the same column form.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..frame_columns import REQUIRED, json_columns
from ._parser import sub_parser

__all__ = ["add_parser", "run"]


def __getattr__(name: str):
    if name == "frame_record":  # moved in 0.6: the stream's record is the library's
        import warnings

        from ..frame_columns import frame_record

        warnings.warn(
            "valid_sklearn.cli.stream.frame_record moved to "
            "valid_sklearn.frame_columns.frame_record; the old name goes in 0.7",
            FutureWarning,
            stacklevel=2,
        )
        return frame_record
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _frame_input(record):
    """A parsed record -> (frame, lidar columns, camera columns, image size)."""
    if not isinstance(record, dict):
        raise ValueError(f"got a JSON {type(record).__name__}; expected an object per frame")
    frame = record.get("frame")
    if frame is None:
        raise ValueError("no 'frame' field; expected the frame id of every record")
    if "lidar" not in record:
        raise ValueError("no 'lidar' field; expected the frame's LiDAR boxes")
    cameras = record.get("cameras", {})
    if not isinstance(cameras, dict):
        raise ValueError("field 'cameras': expected an object of camera name -> boxes")
    return (
        frame,
        _box_columns(record["lidar"], "lidar"),
        {name: _box_columns(boxes, f"camera {name!r}") for name, boxes in cameras.items()},
        record.get("image_size"),
    )


def _box_columns(boxes, name: str) -> dict:
    """Column form as it is; a list of box objects turned into columns."""
    if isinstance(boxes, dict):
        return {k: np.asarray(v, dtype=object if k == "type" else None) for k, v in boxes.items()}
    if isinstance(boxes, list) and not boxes:  # no box: the empty columns of the column form
        return {c: np.zeros(0, dtype=object if c == "type" else None) for c in REQUIRED}
    if isinstance(boxes, list) and all(isinstance(b, dict) for b in boxes):
        keys = list(dict.fromkeys(k for b in boxes for k in b))
        return {k: np.asarray([b.get(k) for b in boxes]) for k in keys}
    raise ValueError(f"field {name!r}: expected columns (an object of lists) or a list of boxes")


def _output(frame: str, rescored: dict) -> str:
    return json.dumps({"frame": frame, "lidar": json_columns(rescored)}, allow_nan=False)


#: The longest record a line may hold (bytes): 100,000 boxes in column form fit in a tenth of
#: it; a longer line is refused by number, without being read whole into memory.
MAX_LINE_BYTES = 64 << 20
#: What one bad record may raise: it is refused by line and frame, and the stream goes on.
_RECORD_ERRORS = (ValueError, TypeError, KeyError, OverflowError, RecursionError, OSError)


def _lines(stdin):
    """``(raw, too_long)`` per line; a line over :data:`MAX_LINE_BYTES` is skipped to its
    end in pieces and given as ``(b"", True)``."""
    while True:
        raw = stdin.readline(MAX_LINE_BYTES + 1)
        if not raw:
            return
        if len(raw) > MAX_LINE_BYTES and not raw.endswith(b"\n"):
            while raw and not raw.endswith(b"\n"):  # the rest of that line, in pieces
                raw = stdin.readline(MAX_LINE_BYTES)
            yield b"", True
        else:
            yield raw, False


def _streams():
    """Standard input and output, or a refusal where the shell closed one (``>&-``)."""
    from ._inputs import Fail

    for name, stream in (("input", sys.stdin), ("output", sys.stdout)):
        if stream is None or not hasattr(stream, "buffer"):
            raise Fail(f"standard {name} is closed; expected the records on standard input "
                       "and somewhere to write the answers on standard output")  # fmt: skip
    return sys.stdin.buffer, sys.stdout


def run(args) -> None:
    from ..frame_columns import frame_id
    from ..frame_verifier import FrameVerifier
    from ..persistence import SavedModel
    from ._inputs import Fail, one_size, read_sizes

    stdin, stdout = _streams()
    every = one_size(args.image_sizes)  # one size for every frame
    sizes = read_sizes(None if every else args.image_sizes)
    if args.model.startswith("pretrained:"):
        raise Fail(
            f"--model {args.model}: the label-free model ranks a detector's scores within a "
            "whole result set, not one frame's; expected a model file from 'valid-sklearn "
            "fit' (or 'valid-sklearn verify --model pretrained:kitti' on a result set)"
        )
    drop = False if args.keep_rejected else None  # None: the model's own rule
    calibration = None
    if args.calib is not None:
        from ..io import read_kitti_calibration

        calibration = read_kitti_calibration(args.calib)
    if args.model.endswith(".onnx"):  # 'valid-sklearn export': onnxruntime computes
        verifier = FrameVerifier.load(
            args.model, image_sizes=sizes, drop_rejected=drop, calibration=calibration
        )
    else:
        verifier = FrameVerifier.from_saved(
            SavedModel.load(args.model), image_sizes=sizes, drop_rejected=drop,
            calibration=calibration,
        )  # fmt: skip
    out_dir = _out_folder(args) if args.out else None
    written: dict[str, int] = {}  # frame -> the line that wrote it under --out
    import signal

    # Ctrl-C ends the stream even where the shell started it with SIGINT ignored (a
    # background job): Python keeps an ignored signal ignored
    signal.signal(signal.SIGINT, signal.default_int_handler)
    done = failed = 0
    line = 0
    try:
        for raw, too_long in _lines(stdin):  # one line at a time: a frame as it comes
            line += 1
            if not too_long and not raw.strip():
                continue
            frame = "?"
            try:
                if too_long:
                    raise ValueError(
                        f"the record is longer than {MAX_LINE_BYTES} bytes; expected one "
                        "frame's boxes a line"
                    )
                try:
                    record = json.loads(raw)
                except RecursionError:
                    raise ValueError("the record nests too deeply; expected one JSON object "
                                     "of columns or boxes") from None  # fmt: skip
                if isinstance(record, dict) and record.get("frame") is not None:
                    frame = frame_id(record["frame"])  # named in any error that follows
                _, lidar, cameras, size = _frame_input(record)
                if out_dir is not None:
                    _check_target(frame, written, args.overwrite)
                size = every if size is None else size
                rescored = verifier.verify(lidar, cameras, frame=frame, image_size=size)
                if out_dir is not None:
                    _write_kitti(out_dir, frame, rescored)
                    written[frame] = line
                done += 1  # before its answer goes out: an interrupt after it counts it
            except _RECORD_ERRORS as exc:  # this frame only
                failed += 1
                text = " ".join(str(exc).split()) or type(exc).__name__
                if isinstance(exc, OverflowError):
                    text = f"a number too large for a float ({text})"
                message = f"line {line} (frame {_short(frame)}): {text}"
                if args.stop_on_error:
                    raise Fail(message) from exc
                print(f"valid-sklearn stream: error: {message}", file=sys.stderr, flush=True)
                continue
            stdout.write(_output(frame, rescored) + "\n")
            stdout.flush()
    except BrokenPipeError:  # the reader went away (`| head`): end quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error at exit
        return
    except KeyboardInterrupt:  # every frame answered so far stays answered
        print(f"valid-sklearn stream: interrupted after {done} frames", file=sys.stderr)
        raise SystemExit(130) from None
    if args.summary:
        print(
            f"valid-sklearn stream: {done} frames verified, {failed} refused",
            file=sys.stderr,
        )


def _short(frame: str) -> str:
    """A frame id as an error names it: a 300-digit one cut, not printed whole."""
    return frame if len(frame) <= 40 else f"{frame[:20]}... ({len(frame)} characters)"


def _check_target(frame: str, written: dict, overwrite: bool) -> None:
    """A frame's file under ``--out`` is ``NNNNNN.txt``, as ``verify`` writes it: any other
    id could name a path outside the folder (``../x``, ``/abs``); a frame written already
    is replaced only with ``--overwrite``."""
    from ..io._text import _check_frame_ids

    _check_frame_ids([frame], "field 'frame'")
    if frame in written and not overwrite:
        raise ValueError(
            f"frame {frame} was written on line {written[frame]} already; expected each "
            "frame once (--overwrite replaces it)"
        )


def _out_folder(args) -> Path:
    from .._atomic import check_folder_target, clear_folder_leftovers
    from ._inputs import check_out, input_paths

    check_out(Path(args.out), [p for p in input_paths(args) if p.exists()])
    folder = check_folder_target(Path(args.out), overwrite=args.overwrite)
    folder.mkdir(parents=True, exist_ok=True)
    clear_folder_leftovers(folder)  # once: each frame's write then skips the folder scan
    return folder


def _write_kitti(folder: Path, frame: str, rescored: dict) -> None:
    """The frame's KITTI result file, as ``verify`` writes it, written aside and renamed."""
    import pandas as pd

    from .._atomic import atomic_file
    from ..io._kitti import frame_lines, kitti_lines
    from ..tables import COLUMNS

    types = np.asarray(rescored["type"], dtype=str)
    spaced = np.char.count(types, " ") + np.char.count(types, "\t") > 0
    if spaced.any() or (np.char.str_len(types) == 0).any():
        raise ValueError(
            f"lidar row {int(np.argmax(spaced))}, field 'type': a class name with white "
            "space; expected one without (KITTI files are space-separated)"
        )
    # the rows passed the frame checks: the columns only need the table's order (a
    # column the record did not give is unknown, as in a detection table)
    n = len(types)
    columns = {c: np.asarray(rescored[c]) if c in rescored else np.full(n, np.nan)
               for c in COLUMNS[2:]}  # fmt: skip
    # float64 and integers spell as pandas spells them; anything else as pandas writes it
    if all(v.dtype == np.float64 or v.dtype.kind in "iu" for v in columns.values()):
        text = frame_lines(types, columns)
    else:
        table = pd.DataFrame(columns)
        table.insert(0, "type", types)
        text = "".join(kitti_lines(table)) if n else ""
    with atomic_file(folder / f"{frame}.txt", "w", sync=False, clear=False) as f:  # all or none
        f.write(text)


def add_parser(sub, common) -> None:
    """The ``stream`` subcommand and its options."""
    p = sub_parser(
        sub,
        "stream",
        [common],
        "verify frames as they arrive on standard input (one JSON object a line)",
        "Read one JSON object a line on standard input, each one frame's LiDAR and camera "
        'boxes (column form: {"frame": "000008", "lidar": {"type": [...], "x1": '
        '[...], ...}, "cameras": {"NAME": {...}}}; "image_size": [w, h] where '
        "--image-sizes does not know the frame), and write each rescored frame to standard "
        "output as one JSON line as soon as it is done, flushed: the LiDAR boxes with score "
        "(final), score_lidar, p_valid, accepted, distance and the camera evidence. A bad "
        "record is one line on standard error naming its line and frame, and the stream goes "
        "on (--stop-on-error ends it, exit status 2). Ctrl-C ends it cleanly (exit status "
        "130).",
        (
            "python make_frames.py | valid-sklearn stream --model model.skops "
            "--image-sizes image_sizes.txt > rescored.jsonl",
            "valid-sklearn stream --model model.skops --out verified/data < frames.jsonl "
            "> /dev/null",
        ),
        reads_files=False,
    )
    p.add_argument(
        "--model",
        required=True,
        help="model file from 'valid-sklearn fit', or its graph from 'valid-sklearn export' "
        "(.onnx: computed by onnxruntime)",
    )
    p.add_argument(
        "--image-sizes",
        help="the frames' image sizes: a 'frame width height' file, a folder of the frames' "
        "images (PNG / JPEG headers are read), or one WIDTHxHEIGHT for every frame "
        "(default: KITTI's own sizes, all 7481 frames of its object training set, shipped)"
        ", for records without an image_size",
    )
    p.add_argument(
        "--calib",
        metavar="PATH",
        help="KITTI calibration (a folder or archive of calib/NNNNNN.txt, or one file for "
        "every frame), for records whose LiDAR boxes have no x1 y1 x2 y2: their 2D boxes "
        "are projected from h w l x y z ry through the frame's P2; e.g. --calib calib.tar.gz",
    )
    p.add_argument(
        "--out",
        help="also write each frame's KITTI result file into this folder (new or empty), as "
        "'verify' writes them",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="write into a non-empty --out, file by file"
    )
    p.add_argument(
        "--keep-rejected",
        action="store_true",
        help="return the boxes a 'drop' model rejects too (by default such a model drops "
        "them; the default model keeps every box, rejected ones scored below the rest)",
    )
    p.add_argument(
        "--stop-on-error", action="store_true", help="end at the first bad record (exit 2)"
    )
    p.add_argument(
        "--summary", action="store_true", help="count frames verified and refused at the end"
    )
    p.set_defaults(func=run)
