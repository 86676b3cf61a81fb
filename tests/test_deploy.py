"""VaLID outside Python: the exported graph is standard ONNX that documents itself, computes
the features and answers of the Python path, runs from the command line, and refuses what it
cannot hold. (Every val frame of every shipped LiDAR: tests/test_frame_verifier.py.)"""

import json
import subprocess
import sys

import numpy as np
import onnx
import pandas as pd
import pytest

from conftest import KITTI
from valid_sklearn import FrameVerifier, __version__, label_detections, make_valid_pipeline
from valid_sklearn.cli import main
from valid_sklearn.deploy import FORMAT, read_metadata, to_onnx
from valid_sklearn.frame_columns import frame_record, iter_frames
from valid_sklearn.peers import PairFusion
from valid_sklearn.tables import KittiFormatError
from valid_sklearn.training import fit_model


@pytest.fixture(scope="module")
def train(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:200])]
    return part, label_detections(part, kitti_val.ground_truth)


@pytest.fixture(scope="module")
def pipe(kitti_val, train):
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    pipe = make_valid_pipeline(cams, kitti_val.image_sizes, max_iter=20, metrics=("3d",),
                               ground_truth=kitti_val.ground_truth, random_state=0)  # fmt: skip
    return pipe.fit(*train)


def frames_of(data, frames, cameras):
    return list(iter_frames(data.lidar["pointgnn"], cameras, frames=frames))


def test_the_graph_is_standard_onnx_that_names_its_inputs_and_layout(pipe, kitti_val, tmp_path):
    graph = to_onnx(pipe, tmp_path / "m.onnx")
    onnx.checker.check_model(onnx.load(tmp_path / "m.onnx"), full_check=True)
    assert {o.domain for o in graph.opset_import} == {"", "ai.onnx.ml"}
    assert {n.domain for n in graph.graph.node} <= {"", "ai.onnx.ml"}
    meta = read_metadata(graph)
    features = pipe[0]
    assert meta["format"] == FORMAT and meta["valid_sklearn_version"] == __version__
    assert meta["classes"] == list(features.classes_) and meta["cameras"] == ["rgb"]
    assert meta["feature_names"] == list(features.get_feature_names_out())
    assert meta["class_thresholds"] == pytest.approx(pipe[-1].class_thresholds_, abs=0)
    assert meta["final_scores"] == pipe[-1].final_scores()
    assert [i[0] for i in meta["inputs"]] == [i.name for i in graph.graph.input]
    # the graph's feature rows are FeatureBuilder's: exactly, but for the three the runtime
    # computes with its own sqrt, sin and cos (a few units in the last place)
    from onnxruntime import InferenceSession

    session = InferenceSession(graph.SerializeToString(), providers=["CPUExecutionProvider"])
    verifier = FrameVerifier.load(tmp_path / "m.onnx", image_sizes=kitti_val.image_sizes)
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    lidar = kitti_val.lidar["pointgnn"]
    rows = lidar[lidar["frame"].isin(kitti_val.frames[1000:1100])]
    want = pd.DataFrame(features.transform(rows), columns=meta["feature_names"], index=rows.index)
    approximate = ["lidar_range", "lidar_sin_ry", "lidar_cos_ry"]
    for frame, boxes, frame_cams in frames_of(kitti_val, kitti_val.frames[1000:1100], cams):
        (got,) = session.run(["features"], verifier.inputs(boxes, frame_cams, frame=frame))
        expected = want.loc[rows.index[rows["frame"] == frame]]
        got = pd.DataFrame(got, columns=meta["feature_names"], index=expected.index)
        exact = expected.drop(columns=approximate)
        assert got[exact.columns].equals(exact), frame
        assert np.allclose(got[approximate], expected[approximate], rtol=1e-15, atol=1e-15)


def test_export_and_stream_through_onnxruntime_answer_as_the_model_file(kitti_val, train,
                                                                         tmp_path):  # fmt: skip
    model = fit_model(*train[:1], {"fpointnet": kitti_val.cameras["fpointnet"]},
                      kitti_val.ground_truth, kitti_val.image_sizes, max_iter=20)  # fmt: skip
    model.save(tmp_path / "m.skops")
    out = tmp_path / "m.onnx"
    assert main(["export", "--model", str(tmp_path / "m.skops"), "--out", str(out)]) == 0
    assert main(["export", "--model", str(tmp_path / "m.skops"), "--out", str(out)]) == 2
    cams = {"fpointnet": kitti_val.cameras["fpointnet"]}
    lines = [frame_record(f, b, c) for f, b, c in frames_of(kitti_val, kitti_val.frames[:150],
                                                            cams)]  # fmt: skip
    answers = {}
    for name in ("m.skops", "m.onnx"):
        command = [sys.executable, "-m", "valid_sklearn", "stream", "--model",
                   str(tmp_path / name), "--image-sizes", str(KITTI / "image_sizes.txt"),
                   "--out", str(tmp_path / f"out_{name}")]  # fmt: skip
        done = subprocess.run(command, input="\n".join(lines) + "\n", capture_output=True,
                              text=True, timeout=300, check=True)  # fmt: skip
        answers[name] = [json.loads(line)["lidar"] for line in done.stdout.splitlines()]
    assert len(answers["m.onnx"]) == len(answers["m.skops"]) == 150
    for got, want in zip(answers["m.onnx"], answers["m.skops"]):
        assert got["accepted"] == want["accepted"] and got["camera"] == want["camera"]
        assert np.allclose(got["score"], want["score"], rtol=0, atol=1e-12)
    files = sorted(p.name for p in (tmp_path / "out_m.skops").iterdir())
    assert len(files) == 150
    for name in files:  # the KITTI files: every field as written, the score to 1e-12
        got, want = ((tmp_path / f"out_{m}" / name).read_text().split("\n") for m in answers)
        assert [g.split()[:-1] for g in got] == [w.split()[:-1] for w in want], name
        scores = [[float(line.split()[-1]) for line in f if line] for f in (got, want)]
        assert np.allclose(*scores, rtol=0, atol=1e-12), name


def test_another_class_matches_by_its_code_as_by_its_name(kitti_val, train):
    """A model without the class one-hot verifies any class; the graph gives every other
    class its own code past the vocabulary, matched only with camera boxes of that code."""
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    pipe = make_valid_pipeline(cams, kitti_val.image_sizes, max_iter=20, metrics=("3d",),
                               class_feature=False, ground_truth=kitti_val.ground_truth,
                               random_state=0).fit(*train)  # fmt: skip
    python = FrameVerifier(pipe)
    graph = FrameVerifier.load(_written(pipe), image_sizes=kitti_val.image_sizes)
    checked = 0
    for frame, boxes, frame_cams in frames_of(kitti_val, kitti_val.frames[2000:2040], cams):
        boxes = pd.DataFrame(boxes, index=np.arange(len(boxes["type"])) + 7)
        boxes.loc[boxes.index[::2], "type"] = "Van"  # every other box, and its camera twin
        cam = pd.DataFrame(frame_cams["rgb"])
        cam.loc[cam.index[::2], "type"] = "Van"
        want = python.verify(boxes, {"rgb": cam}, frame=frame)
        got = graph.verify(boxes, {"rgb": cam}, frame=frame)
        assert got.index.equals(want.index) and list(got.columns) == list(want.columns)
        assert got["accepted"].equals(want["accepted"]) and got["camera"].equals(want["camera"])
        assert np.allclose(got["score"], want["score"], rtol=0, atol=1e-12)
        checked += int((want["camera"] != "none").sum())
    assert checked > 20
    # with no camera box to match, a code past the vocabulary and a negative one are read
    # as the code the graph gives other classes: the same rules and answers
    feeds = graph.inputs(boxes, {"rgb": cam.iloc[:0]}, frame=frame)
    other = len(graph.metadata["classes"])
    answers = [
        graph._session.run(["p_valid", "accepted", "score"],
                           {**feeds, "lidar_classes": np.full(len(boxes), c)})
        for c in (other, other + 5, -1, -(2**40))
    ]  # fmt: skip
    for got in answers[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(got, answers[0]))


def _written(model):
    import tempfile
    from pathlib import Path

    path = Path(tempfile.mkdtemp()) / "m.onnx"
    to_onnx(model, path)
    return path


def test_the_clocs_style_peer_is_a_graph_that_refuses_what_it_does(kitti_val, train, tmp_path):
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    peer = PairFusion(cams, max_epochs=1, random_state=0).fit(*train)
    graph = to_onnx(peer, tmp_path / "peer.onnx")
    assert {n.domain for n in graph.graph.node} == {""}  # no trees: the default domain only
    meta = read_metadata(graph)
    assert meta["verifier"] == "PairFusion" and meta["evidence"] is False
    assert meta["classes"] == peer.class_names_ and meta["threshold"] == peer.threshold_
    onnx_peer = FrameVerifier.load(tmp_path / "peer.onnx")
    python = FrameVerifier(peer)
    frame, boxes, frame_cams = frames_of(kitti_val, kitti_val.frames[7:8], cams)[0]
    got, want = onnx_peer.verify(boxes, frame_cams), python.verify(boxes, frame_cams)
    assert set(got) == set(want) and "camera_iou" not in got  # no match of its own
    np.testing.assert_allclose(got["p_valid"], want["p_valid"], rtol=0, atol=1e-12)
    van = {**boxes, "type": np.array(["Van"] * len(boxes["type"]), dtype=object)}
    for verifier in (python, onnx_peer):  # a class it has no one-hot for, in both
        with pytest.raises(ValueError, match=r"lidar row 0.*'type'.*'Van'"):
            verifier.verify(van, frame_cams, frame=frame)


def test_what_the_graph_cannot_hold_is_refused_by_name(pipe, kitti_val, train, tmp_path):
    (tmp_path / "bad.onnx").write_bytes(b"not a graph")
    with pytest.raises(ValueError, match="bad.onnx: not an ONNX model"):
        FrameVerifier.load(tmp_path / "bad.onnx")
    foreign = to_onnx(pipe)
    del foreign.metadata_props[:]
    onnx.save(foreign, tmp_path / "foreign.onnx")
    with pytest.raises(ValueError, match="metadata 'format': got None"):
        FrameVerifier.load(tmp_path / "foreign.onnx")
    graph = FrameVerifier.load(_written(pipe), image_sizes=kitti_val.image_sizes)
    python = FrameVerifier(pipe)
    frame, boxes, cams = frames_of(
        kitti_val, kitti_val.frames[5:6], {"rgb": kitti_val.cameras["fpointnet"]}
    )[0]
    boxes = {**boxes, "type": np.array(["Van"] * len(boxes["type"]), dtype=object)}
    messages = []
    for verifier in (python, graph):
        with pytest.raises(KittiFormatError) as err:
            verifier.verify(boxes, cams, frame=frame)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "field 'type'" in messages[0]
    assert main(["export", "--model", "m.skops", "--out", str(tmp_path / "m.txt")]) == 2


def test_a_graph_output_is_its_nodes_own_unless_something_reads_it():
    from valid_sklearn.deploy._builder import _Builder

    g = _Builder()
    total = g.op("Add", "a", "b")
    assert g.name(total, "out") == "out" and list(g.nodes[-1].output) == ["out"]
    assert g.name("a", "copy") == "copy" and g.nodes[-1].op_type == "Identity"  # an input
    read = g.op("Mul", "a", "b")
    g.op("Neg", read)
    assert g.name(read, "p") == "p"  # a later node reads it: an Identity, the reader kept
    assert [n.op_type for n in g.nodes] == ["Add", "Identity", "Mul", "Neg", "Identity"]
    assert list(g.nodes[3].input) == [read] and list(g.nodes[4].input) == [read]


def test_the_graphs_logistic_is_scipys_to_the_last_place():
    # onnxruntime's own double Sigmoid is off by 8.7e-7 relative at -23 and 0 below -37: a
    # rejected box's p**b then moves its final score by 1e-10 (seen on TED-S's MLP)
    from onnx import TensorProto, helper
    from onnx.reference import ReferenceEvaluator
    from onnxruntime import InferenceSession
    from scipy.special import expit

    from valid_sklearn.deploy._builder import _Builder
    from valid_sklearn.deploy._models import _sigmoid

    g = _Builder()
    out = _sigmoid(g, "z")
    graph = helper.make_graph(
        g.nodes,
        "logistic",
        [helper.make_tensor_value_info("z", TensorProto.DOUBLE, [None])],
        [helper.make_tensor_value_info(out, TensorProto.DOUBLE, [None])],
        initializer=g.constants,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 21)])
    z = np.concatenate([np.linspace(-745.0, 40.0, 100_001), [-23.2, -0.0, 5e-324]])
    want = expit(z)
    runtime = InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    with np.errstate(over="ignore"):  # exp(-z) is inf below -709, as expit's: 1 / inf is 0
        reference = ReferenceEvaluator(model).run(None, {"z": z})[0]
    for got in (runtime.run(None, {"z": z})[0], reference):
        assert np.abs(got - want).max() <= 2.3e-16
        np.testing.assert_allclose(got[want > 0], want[want > 0], rtol=1e-15, atol=0)


def test_the_graphs_trees_add_their_leaves_as_flat_trees_do(pipe, kitti_val):
    """Each model's TreeEnsemble starts its sum from a lone leaf of its baseline: onnxruntime's
    log-odds are FlatTrees' (the estimator's) bit for bit on every val box, for a model on
    its own columns and on others, and onnx's reference evaluator agrees on a frame's rows."""
    from onnx import TensorProto, helper
    from onnx.reference import ReferenceEvaluator
    from onnxruntime import InferenceSession, SessionOptions

    from valid_sklearn.deploy._builder import _Builder
    from valid_sklearn.deploy._graph import ML_OPSET, OPSET
    from valid_sklearn.deploy._models import _trees
    from valid_sklearn.verifiers._trees import FlatTrees

    features, model = pipe[0], pipe[-1].model_
    X = features.transform(kitti_val.lidar["pointgnn"])
    width = X.shape[1]
    other = list(range(width - 1, -1, -1))  # the same trees on the columns reversed
    g = _Builder()
    _trees(g, "X", [(model, None), (model, other)], (np.zeros(width), np.zeros(width)))
    raws = [n.output[0] for n in g.nodes if n.op_type == "TreeEnsemble"]
    graph = helper.make_graph(
        g.nodes,
        "trees",
        [helper.make_tensor_value_info("X", TensorProto.DOUBLE, ["N", width])],
        [helper.make_tensor_value_info(r, TensorProto.DOUBLE, ["N", 1]) for r in raws],
        initializer=g.constants,
    )
    graph = helper.make_model(
        graph,
        opset_imports=[
            helper.make_opsetid("", OPSET),
            helper.make_opsetid("ai.onnx.ml", ML_OPSET),
        ],
    )
    # one thread, as OnnxFrameVerifier runs (several may split a large frame's trees into
    # partial sums added in another order)
    options = SessionOptions()
    options.intra_op_num_threads = 1
    runtime = InferenceSession(graph.SerializeToString(), options,
                               providers=["CPUExecutionProvider"])  # fmt: skip
    got = np.concatenate([np.hstack(runtime.run(None, {"X": X[i : i + 8]}))
                          for i in range(0, len(X), 8)])  # fmt: skip
    assert len(raws) == 2 and np.array_equal(got[:, 0], FlatTrees(model).raw(X))
    assert np.array_equal(got[:, 1], FlatTrees(model).raw(X[:, other]))
    assert not np.array_equal(got[:, 0], got[:, 1])  # the second read other columns
    reference = np.hstack(ReferenceEvaluator(graph).run(None, {"X": X[:7]}))
    assert np.array_equal(reference, got[:7])
    # the trees walk a frame's rows only, and one row of zeros for a frame without boxes
    for run in (runtime.run, ReferenceEvaluator(graph).run):
        assert [len(r) for r in run(None, {"X": X[:0]})] == [1, 1]
