"""Tables and files: results.csv, the paper's Table I beside ours (md, csv, tex)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .runner import EvaluationResult, msee_table

__all__ = ["PAPER_TABLE1", "PAPER_TIMING_S", "horizon_table", "table1", "write_reports"]

#: The paper's Table I, MSEE in cm^2: data set -> {column: value}.
PAPER_TABLE1: dict[str, dict[str, float]] = {
    "cmu-paper": {
        "ID": 21.92,
        "RLS-PAA": 5.57,
        "NN w/o (ID net)": 27.51,
        "NN w/o (RLS net)": 30.27,
    },
    "kinect": {"ID": 27.35, "RLS-PAA": 12.04, "NN w/o (ID net)": 29.65, "NN w/o (RLS net)": 16.40},
    "tv": {"ID": 2.91, "RLS-PAA": 2.23, "NN w/o (ID net)": 3.19, "NN w/o (RLS net)": 2.51},
    "ti": {"ID": 4.29, "RLS-PAA": 1.32, "NN w/o (ID net)": 5.32, "NN w/o (RLS net)": 4.26},
}
#: The paper's timing, seconds per sample (MATLAB, 2.7 GHz i5).
PAPER_TIMING_S = {"RLS-PAA": 0.031, "ID": 0.375}
#: Our method behind each of the paper's columns.
PAPER_COLUMNS = {
    "ID": "identifier",
    "RLS-PAA": "rls-paa",
    "NN w/o (ID net)": "nn-static-id",
    "NN w/o (RLS net)": "nn-static",
}


def table1(result: EvaluationResult, protocol: str = "causal") -> pd.DataFrame:
    """Rows data sets; for each of the paper's columns, ours and the paper's; then the rest."""
    ours = msee_table(result.results, protocol)
    cols: dict[str, pd.Series] = {}
    for paper_col, method in PAPER_COLUMNS.items():
        if method in ours.columns:
            cols[f"{paper_col}: ours ({method})"] = ours[method]
        cols[f"{paper_col}: paper"] = pd.Series(
            {d: PAPER_TABLE1.get(d, {}).get(paper_col, float("nan")) for d in ours.index}
        )
    for method in ours.columns:
        if method not in PAPER_COLUMNS.values():
            cols[method] = ours[method]
    table = pd.DataFrame(cols)
    table.index.name = "dataset"
    return table


def horizon_table(
    result: EvaluationResult, metric: str = "msee_cm2", protocol: str = "causal"
) -> pd.DataFrame:
    """A metric per data set x method (rows) and horizon (columns)."""
    r = result.results
    sel = r[(r.metric == metric) & (r.axis == "all") & (r.protocol == protocol)]
    return sel.pivot_table(
        index=["dataset", "method"], columns="horizon", values="value", aggfunc="first"
    )


def _markdown(df: pd.DataFrame, digits: int = 2) -> str:
    cols = [str(df.index.name or "")] + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for idx, row in df.iterrows():
        cells = ["" if pd.isna(v) else f"{v:.{digits}f}" for v in row]
        lines.append("| " + " | ".join([str(idx), *cells]) + " |")
    return "\n".join(lines)


def format_table1(result: EvaluationResult) -> str:
    """Table I as Markdown, with the notes a reader needs."""
    lines = []
    if result.quick:
        lines.append(
            "**Quick run: a few trials and 5 epochs; these are not the paper's numbers.**\n"
        )
    lines.append(
        "MSEE (cm^2) on held-out trials, causal protocol; the paper's numbers beside ours."
    )
    lines.append("")
    lines.append(_markdown(table1(result)))
    for protocol in ("apriori", "aposteriori"):
        if (result.results.protocol == protocol).any():
            t = msee_table(result.results, protocol)
            lines += [
                "",
                f"Adaptive networks under the {protocol} protocol (MSEE, cm^2):",
                "",
                _markdown(t),
            ]
    lines += [
        "",
        "Notes: cmu-paper is the authors' processed file (not a 3-D wrist trajectory);",
        "cmu is the corrected right wrist, for which the paper has no numbers. The paper",
        "evaluated on its training trials with its own protocols; see the docs.",
    ]
    for name, why in result.skipped.items():
        lines.append(f"Skipped {name}: {why}")
    return "\n".join(lines)


def write_reports(result: EvaluationResult, out: Path) -> list[Path]:
    """Write results.csv, calibration.csv, table1.{md,csv,tex}, horizons.csv into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    p = out / "results.csv"
    result.results.to_csv(p, index=False)
    paths.append(p)
    p = out / "calibration.csv"
    result.calibration.to_csv(p, index=False)
    paths.append(p)
    t1 = table1(result)
    p = out / "table1.csv"
    t1.to_csv(p)
    paths.append(p)
    p = out / "table1.md"
    p.write_text(format_table1(result) + "\n")
    paths.append(p)
    p = out / "table1.tex"
    p.write_text(t1.to_latex(float_format=lambda v: f"{v:.2f}", na_rep="--"))
    paths.append(p)
    p = out / "horizons.csv"
    horizon_table(result).to_csv(p)
    paths.append(p)
    return paths
