"""The house: every room on its floor of the data flow, no import running back up or in a
circle, no module too long to read, the public names where users import them, and the
deprecated module paths gone."""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "valid_sklearn"

#: The data flow, bottom up: a module imports only from its floor or the ones below.
FLOORS = [
    ("foundations", ["_defaults", "_lazy", "_progress", "_atomic", "_schema", "_zip", "_pairs",
                     "_pandas_compat",
                     "_threads", "_sklearn_compat", "tables", "image_sizes", "geometry"]),
    ("files", ["io", "projection", "datasets"]),
    ("evaluation core", ["metrics._devkit", "metrics._strata", "metrics._frames",
                         "metrics._matching", "metrics._plan", "metrics._kitti",
                         "metrics.stages"]),
    ("labels and features", ["labels", "_feature_arrays", "features"]),
    ("final scores", ["fusion"]),
    ("verifiers and peers", ["verifiers", "peers"]),
    ("pipeline and rescoring", ["pipeline", "_prepared", "rescoring"]),
    ("scorer", ["metrics._scorer", "metrics"]),
    ("models, scale, reports", ["label_free", "persistence", "training", "pretrained", "scale",
                                "report"]),
    ("the deployed end", ["frame_columns", "frame_reader", "deploy", "frame_verifier"]),
    ("experiment", ["experiment"]),
    ("command line", ["cli", "__main__"]),
]  # fmt: skip
MAX_LINES = 450


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        name = ".".join(parts)
        yield name, path


def _floor(name: str) -> int:
    best = None
    for i, (_, rooms) in enumerate(FLOORS):
        for room in rooms:
            if name == room or name.startswith(room + "."):
                if best is None or len(room) > best[1]:
                    best = (i, len(room))
    assert best is not None, f"valid_sklearn.{name} is on no floor of tests/test_layout.py"
    return best[0]


def _imports(name: str, path: Path):
    """(imported module, line, at module level) for every import of the package's own."""
    tree = ast.parse(path.read_text())
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    top = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - node.level + 1]
            stem = ".".join([*base, *(node.module.split(".") if node.module else [])])
            targets = (
                [stem] if node.module else [f"{stem}.{a.name}".lstrip(".") for a in node.names]
            )
            for t in targets:
                yield t.lstrip("."), node.lineno, id(node) in top
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("valid_sklearn."):
            yield node.module.removeprefix("valid_sklearn."), node.lineno, id(node) in top


def _resolve(target: str, known: set[str]) -> str | None:
    while target and target not in known:
        target = target.rpartition(".")[0]
    return target or None


def test_every_import_stays_on_its_floor_or_below():
    mods = dict(_modules())
    known = set(mods) | {""}
    bad = []
    for name, path in mods.items():
        if not name:
            continue  # the package's lazy table names every floor
        for target, line, _ in _imports(name, path):
            target = _resolve(target, known)
            if target and _floor(target) > _floor(name):
                bad.append(f"valid_sklearn.{name}:{line} imports valid_sklearn.{target}")
    assert not bad, "imports running back up the data flow:\n" + "\n".join(bad)


@pytest.mark.parametrize("lazy", [False, True], ids=["module level", "lazy imports too"])
def test_no_import_circle(lazy):
    mods = dict(_modules())
    known = set(mods)
    graph = {
        name: {_resolve(t, known) for t, _, top in _imports(name, path) if top or lazy}
        - {None, name}
        for name, path in mods.items()
    }
    state: dict[str, int] = {}

    def visit(node, trail):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                pytest.fail("import circle: " + " -> ".join([*trail, node, nxt]))
            if nxt not in state:
                visit(nxt, [*trail, node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


def test_no_module_too_long_to_read():
    long = {
        name: n
        for name, path in _modules()
        if (n := len(path.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_public_names_import_from_the_top_and_stay_lean():
    names = "FeatureBuilder, VaLIDVerifier, HGBVerifier, PairFusion, make_valid_pipeline, "
    names += "KittiAPScorer, kitti_evaluate, label_detections, rescore_detections"
    code = (
        "import sys, valid_sklearn; lean = not any(m in sys.modules for m in "
        "('torch', 'sklearn', 'skorch'));"
        f"from valid_sklearn import {names};"
        "from valid_sklearn.verifiers import MatchVerifier, OperatingPointMixin;"
        "print(lean, HGBVerifier.__module__, PairFusion.__module__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == [
        "True",
        "valid_sklearn.verifiers._hgb",
        "valid_sklearn.peers._clocs",
    ]


@pytest.mark.parametrize(
    "old", ["verifier", "hgb_verifier", "baselines", "operating_point", "pair_fusion"]
)
def test_the_deprecated_paths_are_gone(old):
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(f"valid_sklearn.{old}")
    with pytest.raises(ImportError):
        from valid_sklearn.persistence import fit_model  # noqa: F401 - valid_sklearn.training
