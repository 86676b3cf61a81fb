"""Write the demo's results into docs/results.md, so that the numbers there cannot drift.

    valid-sklearn demo --out demo_out          # the three default frame splits
    python scripts/readme_results.py demo_out  # rewrites the block between the markers

The block between ``<!-- demo-results:start -->`` and ``<!-- demo-results:end -->`` is
replaced by tables built from ``demo_out/summary.csv``, ``table1.csv``, ``methods.csv`` and
``ted_s_tables.csv``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

import pandas as pd

README = Path(__file__).resolve().parents[1] / "docs" / "results.md"
START, END = "<!-- demo-results:start -->", "<!-- demo-results:end -->"
MAIN = ["VaLID Frustum-PointNets", "VaLID YOLO (saw val)", "VaLID both cameras"]
CONTROLS = [
    "VaLID both cameras, rescore only",
    "VaLID no camera",
    "LiDAR score cut, same TPs",
    "MatchVerifier both cameras",
    "VaLIDVerifier (MLP) both cameras",
    "VaLID both cameras, paper's features",
]


def _cell(summary: pd.DataFrame, measure: str, scale: float, fmt: str) -> pd.Series:
    part = summary[summary["measure"] == measure].set_index(["lidar", "class", "setting"])
    return (
        (scale * part["mean"]).map(fmt.format)
        + " ± "
        + (scale * part["std"]).map(fmt.replace("+", "").format)
    )


def tables(out: Path) -> str:
    summary = pd.read_csv(out / "summary.csv")
    t1 = pd.read_csv(out / "table1.csv").set_index(["lidar", "class", "setting"])
    n = int(summary["n_splits"].max())
    view = pd.DataFrame(
        {
            "FP removed %": _cell(summary, "fp_reduction", 100, "{:.1f}"),
            "TP lost %": _cell(summary, "tp_loss", 100, "{:.2f}"),
            "3D AP R40 mod. gain": _cell(summary, "gain_moderate", 1, "{:+.2f}"),
        }
    )
    lines = [
        f"Means ± standard deviations over {n} frame splits (seeds of `valid-sklearn demo`), "
        "each training on one half of the 3769 val frames and testing on the other; labels "
        "3D IoU >= 0.7 Car, 0.5 Pedestrian/Cyclist; default parameters.",
        "",
        "| LiDAR | class | setting | LiDAR-only AP mod. | FP removed % | TP lost % "
        "| 3D AP R40 mod. gain |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for (lidar, cls, setting), row in view.iterrows():
        if setting not in MAIN + CONTROLS:
            continue
        base = t1.loc[(lidar, cls, "LiDAR only"), "AP moderate"]
        lines.append(
            f"| {lidar} | {cls} | {setting} | {base:.2f} | {row['FP removed %']} | "
            f"{row['TP lost %']} | {row['3D AP R40 mod. gain']} |"
        )
    lines += [
        "",
        "The devkit's own 3D counts (Table I of the paper; every kept box matched one to one, "
        "DontCare and neutral boxes excluded), means over the splits:",
        "",
        "| LiDAR | class | setting | TP easy | FP easy | TP hard | FP hard | AP easy | AP mod. "
        "| AP hard |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for (lidar, cls, setting), r in t1.iterrows():
        lines.append(
            f"| {lidar} | {cls} | {setting} | {r['TP easy']:.0f} | {r['FP easy']:.0f} | "
            f"{r['TP hard']:.0f} | {r['FP hard']:.0f} | {r['AP easy']:.2f} | "
            f"{r['AP moderate']:.2f} | {r['AP hard']:.2f} |"
        )
    methods = pd.read_csv(out / "methods.csv")
    lines += [
        "",
        "VaLID (the package's default), the paper's VaLID recipe (MLP, Adam 1e-4, 50 epochs, "
        "p >= 0.5, `score * p`, rejected boxes dropped) and the CLOCs-style pair fusion "
        "(`PairFusion`) on the same splits: 3D AP R40 and its gain over LiDAR only per "
        "difficulty, FP removed / TP lost (the CLOCs-style fusion at the operating point that "
        "keeps as many true positives as VaLID; it drops nothing itself), training CPU "
        "seconds, means over the splits:",
        "",
        "| LiDAR | class | camera | method | AP easy | AP mod. | AP hard | gain easy | gain mod. "
        "| gain hard | FP removed % | TP lost % | fit s |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for _, r in methods.iterrows():
        if r["method"] == "LiDAR only":
            gains, counts = "| | |", "| | |"
        else:
            gains = f"{r['gain easy']:+.2f} | {r['gain mod']:+.2f} | {r['gain hard']:+.2f} |"
            counts = f"{r['FP removed %']:.1f} | {r['TP lost %']:.2f} | {r['fit s']:.0f} |"
        if r["method"] == "LiDAR only":
            lines.append(
                f"| {r['lidar']} | {r['class']} | {r['camera']} | LiDAR only | "
                f"{r['AP easy']:.2f} | {r['AP mod']:.2f} | {r['AP hard']:.2f} | | | | | | |"
            )
            continue
        lines.append(
            f"| {r['lidar']} | {r['class']} | {r['camera']} | {r['method']} | "
            f"{r['AP easy']:.2f} | {r['AP mod']:.2f} | {r['AP hard']:.2f} | {gains} {counts}"
        )
    ted_path = out / "ted_s_tables.csv"
    if ted_path.exists():
        ted = pd.read_csv(ted_path)
        cols = [c for c in ted.columns if c not in ("source", "setting")]
        lines += [
            "",
            "TED-S, the paper's own LiDAR detector: the paper's Tables I and II (devkit 3D "
            "TP/FP, 3D and 2D AP R40, Car) for our camera settings, means over the splits of "
            "the test halves, beside the paper's published TED rows (on all of val; its "
            "cameras are MonoDETR, YOLO-NAS and GroundingDINO, not ours, so only its LiDAR-only "
            "row compares number for number):",
            "",
            "| source | setting | " + " | ".join(cols) + " |",
            "|---|---|" + "---:|" * len(cols),
        ]
        for _, r in ted.iterrows():
            cells = []
            for c in cols:
                v = r[c]
                if pd.isna(v):
                    cells.append("")
                elif isinstance(v, str):
                    try:
                        v = float(v)
                    except ValueError:
                        cells.append(v)
                        continue
                    cells.append(f"{v:.0f}" if c.startswith(("TP", "FP")) else f"{v:.2f}")
                else:
                    cells.append(f"{v:.0f}" if c.startswith(("TP", "FP")) else f"{v:.2f}")
            lines.append(f"| {r['source']} | {r['setting']} | " + " | ".join(cells) + " |")
    gains = out / "distance_gains.csv"
    if gains.exists():
        dist = pd.read_csv(gains)
        dist = dist[dist["camera"] == dist["camera"].iloc[-1]]  # the last camera setting
        lines += [
            "",
            "Where the camera helps: 3D AP R40 moderate per distance band "
            f"({dist['camera'].iloc[0]}; `kitti_evaluate(..., by='distance')`: ground truth "
            "outside a band neutral, false "
            "positives in their own band, the bands adding up to the whole), LiDAR only and "
            "the gains of VaLID and the CLOCs-style fusion, means over the splits:",
            "",
            "| LiDAR | class | band | ground truth | LiDAR-only AP | VaLID gain "
            "| CLOCs-style gain |",
            "|---|---|---|---:|---:|---:|---:|",
        ]
        for _, r in dist.iterrows():
            lines.append(
                f"| {r['lidar']} | {r['class']} | {r['stratum']} | {r['n_gt']:.0f} | "
                f"{r['LiDAR only AP']:.2f} | {r['VaLID gain']:+.2f} | "
                f"{r['CLOCs-style gain']:+.2f} |"
            )
    finals = out / "final_scores.csv"
    if finals.exists():
        fin = pd.read_csv(finals, dtype={"b per split": str})
        main = fin[fin["setting"].isin(MAIN)]
        lines += [
            "",
            "The final score VaLID chose per class in each split (`b` of `score**(1-b) * p**b`: "
            "0 the LiDAR ranking, 0.5 the product's, 1 the verifier's `p` alone):",
            "",
            "| LiDAR | class | setting | b per split |",
            "|---|---|---|---|",
        ]
        for _, r in main.iterrows():
            lines.append(f"| {r['lidar']} | {r['class']} | {r['setting']} | {r['b per split']} |")
    lines += [
        "",
        f"Generated by `scripts/readme_results.py` (Python {platform.python_version()}).",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out", type=Path, nargs="?", default=Path("demo_out"))
    args = parser.parse_args()
    text = README.read_text()
    head, _, rest = text.partition(START)
    _, _, tail = rest.partition(END)
    if not rest:
        raise SystemExit(f"{README}: no {START} marker")
    new = f"{head}{START}\n{tables(args.out)}\n{END}{tail}"
    fd, tmp = tempfile.mkstemp(dir=README.parent, prefix=".README.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(new)
    os.replace(tmp, README)
    print(f"{README}: results block rewritten from {args.out}")


if __name__ == "__main__":
    main()
