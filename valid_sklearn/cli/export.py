"""``valid-sklearn export``: a model file as one ONNX graph for any ONNX runtime."""

from __future__ import annotations

from pathlib import Path

from ._inputs import Fail
from ._parser import sub_parser

__all__ = ["add_parser", "run"]


def run(args) -> None:
    from ..persistence import SavedModel

    out = Path(args.out)
    if out.suffix != ".onnx":
        raise Fail(f"--out {out}: expected a file name ending in .onnx")
    if out.is_dir():
        raise Fail(f"--out {out}: is a folder; expected the path of one .onnx file")
    if out.exists() and not args.overwrite:
        raise Fail(f"--out {out}: exists; pass --overwrite to replace it")
    if args.model.startswith("pretrained:"):
        raise Fail(
            f"--model {args.model}: the label-free model ranks a detector's scores within a "
            "whole result set, not one frame's; expected a model file from 'valid-sklearn fit'"
        )
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise Fail("export needs the onnx extra: pip install 'valid-sklearn[onnx]'") from None
    from ..deploy import to_onnx

    model = SavedModel.load(args.model)
    try:
        graph = to_onnx(model, out)
    except TypeError as exc:
        raise Fail(f"--model {args.model}: {exc}") from None
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB, {len(graph.graph.node)} nodes, "
          f"cameras {', '.join(model.camera_names) or 'none'})")  # fmt: skip


def add_parser(sub, common) -> None:
    """The ``export`` subcommand and its options."""
    p = sub_parser(
        sub,
        "export",
        [common],
        "write a model file as one ONNX graph (onnxruntime, TensorRT, C++)",
        "Write everything 'valid-sklearn stream' does to one frame (each camera's best "
        "same-class match, the features, the verifier, the class thresholds and the final "
        "score) as one ONNX graph of standard operators. Its inputs are one frame's LiDAR "
        "boxes, each camera's boxes and the image size; its outputs p_valid, accepted and "
        "score; class and camera names, the feature layout and the training summary are in "
        "its metadata. 'valid-sklearn stream --model m.onnx' runs it through onnxruntime.",
        "valid-sklearn export --model model.skops --out model.onnx",
        reads_files=False,
    )
    p.add_argument("--model", required=True, help="model file from 'valid-sklearn fit'")
    p.add_argument("--out", required=True, help="the graph to write (.onnx)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.set_defaults(func=run)
