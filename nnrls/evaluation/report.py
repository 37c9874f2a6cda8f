"""Tables and files: results.csv, the paper's Table I beside ours (md, csv, tex)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..data import FRAME_RATES
from ..data.directory import probe_writable
from .lead_tables import (
    body_long,
    format_planning,
    format_regret,
    planning_table,
)
from .runner import EvaluationResult, msee_table
from .stats import bootstrap_intervals, paired_comparisons

__all__ = [
    "MANIFEST",
    "PAPER_TABLE1",
    "PAPER_TIMING_S",
    "REPORT_FILES",
    "check_writable",
    "format_console",
    "format_planning",
    "format_regret",
    "horizon_table",
    "planning_table",
    "seed_summary",
    "table1",
    "write_reports",
]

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
    paper_sets = [d for d in ours.index if d in PAPER_TABLE1]  # no paper columns without
    for paper_col, method in PAPER_COLUMNS.items():
        if method in ours.columns:
            cols[f"{paper_col}: ours ({method})"] = ours[method]
        if paper_sets:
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
    result: EvaluationResult,
    metric: str = "msee_cm2",
    protocol: str = "causal",
    *,
    recommended_only: bool = False,
) -> pd.DataFrame:
    """A metric per data set x method (rows) and horizon (columns).

    `recommended_only` keeps the recommended methods, the paper's RLS-PAA and, per data
    set, the baseline with the lowest MSEE (the console's short version).
    """
    r = result.results
    sel = r[(r.metric == metric) & (r.axis == "all") & (r.protocol == protocol)]
    if recommended_only:
        from .methods import BASELINES, RECOMMENDED

        keep = []
        for ds in sel.dataset.unique():
            best = _best_baseline(r, str(ds), protocol)
            keep += [(ds, m) for m in (*RECOMMENDED, "rls-paa", best) if m]
        idx = pd.MultiIndex.from_frame(sel[["dataset", "method"]])
        sel = sel[idx.isin(keep)]
        del BASELINES
    return sel.pivot_table(
        index=["dataset", "method"], columns="horizon", values="value", aggfunc="mean"
    )


def table1_latex(t1: pd.DataFrame, width: int = 8) -> str:
    """Table I as LaTeX tables of at most `width` columns each, with captions: the
    paper's four columns (ours and the paper's), then the other methods."""
    paper = [c for c in t1.columns if ":" in c]
    rest = [c for c in t1.columns if ":" not in c]
    chunks = [paper[i : i + width] for i in range(0, len(paper), width)]
    chunks += [rest[i : i + width] for i in range(0, len(rest), width)]
    out = []
    for i, cols in enumerate(chunks):
        first = i == 0
        with_paper = any(": paper" in str(c) for c in cols)
        caption = (
            "MSEE (cm$^2$) on held-out trials, causal protocol: the paper's Table I "
            "columns, ours beside the paper's."
            if first and with_paper
            else "MSEE (cm$^2$) on held-out trials, causal protocol."
            if first
            else f"MSEE (cm$^2$) of the other methods, causal protocol (part {i})."
        )
        sub = t1[cols].rename(columns=lambda c: str(c).replace(": ", " "))
        out.append(
            sub.to_latex(
                float_format=lambda v: f"{v:.2f}",
                na_rep="--",
                caption=caption,
                label=f"tab:table1-{i + 1}",
            )
        )
    return "\n".join(out)


def _best_baseline(results: pd.DataFrame, dataset: str, protocol: str = "causal") -> str:
    """The baseline with the lowest overall MSEE on `dataset` ('' if none ran)."""
    from .methods import BASELINES

    r = results
    sel = r[
        (r.dataset == dataset)
        & (r.metric == "msee_cm2")
        & (r.horizon == "all")
        & (r.axis == "all")
        & (r.protocol == protocol)
        & (r.method.isin(BASELINES))
    ]
    if sel.empty:
        return ""
    return str(sel.groupby("method").value.mean().idxmin())


def format_console(result: EvaluationResult) -> str:
    """Table I for a terminal (at most 100 columns): the paper's RLS-PAA, identifier and
    network without adaptation (ours, the paper's in parentheses), the recommended
    methods and the best baseline. The full table is in ``table1.md``."""
    ours = msee_table(result.results)
    from .methods import RECOMMENDED

    def cell(ds: str, method: str, paper: str | None = None) -> str:
        has = method in ours.columns and ds in ours.index
        v = float(ours.loc[ds, method]) if has else float("nan")  # type: ignore[arg-type]
        text = "-" if np.isnan(v) else _number(v)
        ref = PAPER_TABLE1.get(ds, {}).get(paper or "")
        return f"{text} ({ref:.2f})" if ref is not None else text

    paper = any(ds in PAPER_TABLE1 for ds in ours.index)  # else no "(paper)" anywhere
    shown = [(m, p) for m, p in (("rls-paa", "RLS-PAA"), ("identifier", "ID"),
             ("nn-static", "NN w/o (RLS net)")) if paper or m in ours.columns]  # fmt: skip
    head = ["dataset"] + [f"{m} (paper)" if paper else m for m, _ in shown]
    head += [m for m in RECOMMENDED if m in ours.columns] + ["best baseline"]
    rows = []
    for ds in ours.index:
        best = _best_baseline(result.results, str(ds))
        row = [str(ds)] + [cell(ds, m, p) for m, p in shown]
        row += [cell(ds, m) for m in RECOMMENDED if m in ours.columns]
        row.append(f"{cell(ds, best)} {best}" if best else "-")
        rows.append(row)
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    fmt = " ".join(f"{{:<{w}}}" for w in widths)
    lines = []
    if result.quick:
        lines.append("Quick run: a few trials and 5 epochs; these are not the paper's numbers.")
    lines.append(
        "MSEE (cm^2) on held-out trials, causal protocol"
        + ("; the paper's in parentheses." if paper else " (no data set of the paper's).")
    )
    lines += [fmt.format(*head).rstrip(), fmt.format(*["-" * w for w in widths])]
    lines += [fmt.format(*r).rstrip() for r in rows]
    lines.append("Every method and protocol: table1.md, horizons.csv, results.csv.")
    rates = {ds: FRAME_RATES.get(str(ds)) for ds in ours.index}
    known = [f"{ds} {1000.0 / r:.3g} ms" for ds, r in rates.items() if r]
    if known:
        lines += textwrap.wrap("A horizon h is h frames: " + ", ".join(known) + " a frame.", 99)
    for name, why in result.skipped.items():
        lines.append(f"Skipped {name}: {why}"[:100])
    return "\n".join(lines)


def seed_summary(results: pd.DataFrame) -> pd.DataFrame:
    """Mean and standard deviation of every cell over the seeds (``summary.csv``)."""
    keys = ["dataset", "method", "protocol", "horizon", "axis", "metric"]
    if results.empty:
        return pd.DataFrame(columns=[*keys, "mean", "std", "seeds"])
    g = results.groupby(keys, sort=False)["value"]
    out = g.agg(["mean", "std", "count"]).reset_index()
    return out.rename(columns={"count": "seeds"})


def _comparisons(result: EvaluationResult) -> pd.DataFrame:
    from .methods import ADAPTIVE_NETWORKS, BASELINES, METHODS, RECOMMENDED

    candidates = [m for m in METHODS if m in ADAPTIVE_NETWORKS or m in RECOMMENDED]
    return paired_comparisons(result.per_trial, candidates, BASELINES)


def _number(v: float, digits: int = 2) -> str:
    """`digits` decimals, or 3 significant digits below 1 (0.0097 is not "0.01")."""
    return f"{v:.{digits}f}" if abs(v) >= 1 or v == 0 else f"{v:.3g}"


def _markdown(df: pd.DataFrame, digits: int = 2) -> str:
    cols = [str(df.index.name or "")] + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for idx, row in df.iterrows():
        cells = ["" if pd.isna(v) else _number(v, digits) for v in row]
        lines.append("| " + " | ".join([str(idx), *cells]) + " |")
    return "\n".join(lines)


def format_table1(result: EvaluationResult) -> str:
    """Table I as Markdown, with the notes a reader needs."""
    lines = []
    if result.quick:
        lines.append(
            "**Quick run: a few trials and 5 epochs; these are not the paper's numbers.**\n"
        )
    t1 = table1(result)
    lines.append(
        "MSEE (cm^2) on held-out trials, causal protocol"
        + (
            "; the paper's numbers beside ours."
            if any(": paper" in str(c) for c in t1.columns)
            else " (no data set of the paper's, so none of its numbers)."
        )
    )
    lines.append("")
    lines.append(_markdown(t1))
    if len(result.seeds) > 1:
        sel = result.results
        sel = sel[
            (sel.metric == "msee_cm2")
            & (sel.horizon == "all")
            & (sel.axis == "all")
            & (sel.protocol == "causal")
        ]
        sd = sel.pivot_table(index="dataset", columns="method", values="value", aggfunc="std")
        lines += [
            "",
            f"The numbers above are means over the seeds {list(result.seeds)}; their "
            "standard deviations (MSEE, cm^2):",
            "",
            _markdown(sd),
        ]
    for protocol in ("apriori", "aposteriori"):
        if (result.results.protocol == protocol).any():
            t = msee_table(result.results, protocol)
            lines += [
                "",
                f"Adaptive networks under the {protocol} protocol (MSEE, cm^2):",
                "",
                _markdown(t),
            ]
    ran = set(result.info)
    notes = []
    if "cmu-paper" in ran:
        notes.append("cmu-paper is the authors' processed file (not a 3-D wrist trajectory).")
    if "cmu" in ran:
        notes.append("cmu is the corrected right wrist, for which the paper has no numbers.")
    if ran & {"tv", "ti", "kinect", "cmu-paper"}:
        notes.append("The paper evaluated on its training trials with its own protocols.")
    if notes:
        lines += ["", "Notes: " + " ".join(notes) + " See the docs."]
    for name, why in result.skipped.items():
        lines.append(f"Skipped {name}: {why}")
    return "\n".join(lines)


#: The tables :func:`write_reports` writes (besides ``manifest.json`` and figures).
REPORT_FILES = (
    "results.csv",
    "selection.csv",
    "calibration.csv",
    "table1.csv",
    "table1.md",
    "table1.tex",
    "horizons.csv",
    "summary.csv",
    "intervals.csv",
    "comparisons.csv",
    "timings.csv",
    "body.csv",
    "planning.csv",
    "regret.csv",
)
MANIFEST = "manifest.json"


def check_writable(out: Path) -> Path:
    """Create `out` if needed and check that files can be written in it, or raise.

    Called before any work, so that an unwritable output folder fails at once with a
    clear message rather than after a long evaluation.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} exists and is not a folder")
    try:
        probe_writable(out)
    except OSError as exc:
        raise PermissionError(f"cannot write into the output folder {out}: {exc}") from exc
    return out


def _intervals(result: EvaluationResult) -> pd.DataFrame:
    """The bootstrap intervals of the study at the paper's horizons and, when it ran, of
    the planning study (``lead_set`` says which; horizons in frames)."""
    parts = [bootstrap_intervals(result.per_trial).assign(lead_set="horizon")]
    if result.planning is not None:
        parts.append(bootstrap_intervals(result.planning.per_trial).assign(lead_set="planning"))
    return pd.concat(parts, ignore_index=True)


#: the tables of a run that need nothing but its rows (kept when a report fails)
RAW_TABLES: dict[str, Callable[[EvaluationResult], pd.DataFrame]] = {
    "results.csv": lambda r: r.file_results(), "selection.csv": lambda r: r.selection_table(),
    "calibration.csv": lambda r: r.calibration, "timings.csv": lambda r: r.timings}  # fmt: skip
INCOMPLETE = "incomplete"


def _keep_raw(result: EvaluationResult, out: Path, previous: bool) -> str:
    """After a report failed: what can be written of :data:`RAW_TABLES`, into a fresh
    ``out/incomplete`` (replacing an earlier one, whole); the sentence that says where
    they are (`previous`: whether `out` holds an earlier complete output). Never raises."""
    before = (f"{out} keeps the previous run's complete output" if previous
              else f"no report was written to {out}")  # fmt: skip
    folder = out / INCOMPLETE
    tmp: Path | None = None
    try:
        if folder.exists() and not folder.is_dir():
            raise FileExistsError(f"{folder} exists and is not a folder")
        tmp = Path(tempfile.mkdtemp(prefix=".nnrls-incomplete-", dir=out))
        kept = []
        for name, table in RAW_TABLES.items():
            try:
                table(result).to_csv(tmp / name, index=False)
                kept.append(name)
            except Exception:  # keep whatever can be kept
                (tmp / name).unlink(missing_ok=True)
        if not kept:
            return f"the reports failed; {before}, and none of this run's tables could be kept"
        shutil.rmtree(folder, ignore_errors=True)  # an earlier failure's: superseded
        os.replace(tmp, folder)
    except Exception as exc:  # the report's own error is the one to raise
        return f"the reports failed; {before}, and this run's tables could not be kept ({exc})"
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return f"the reports failed; {before}, and this run's {', '.join(kept)} are in {folder}"


def _write_tables(result: EvaluationResult, folder: Path) -> list[str]:
    for name, table in RAW_TABLES.items():
        table(result).to_csv(folder / name, index=False)
    t1 = table1(result)
    t1.to_csv(folder / "table1.csv")
    (folder / "table1.md").write_text(format_table1(result) + "\n")
    (folder / "table1.tex").write_text(table1_latex(t1))
    horizon_table(result).to_csv(folder / "horizons.csv")
    seed_summary(result.results).to_csv(folder / "summary.csv", index=False)
    _intervals(result).to_csv(folder / "intervals.csv", index=False)
    _comparisons(result).to_csv(folder / "comparisons.csv", index=False)
    skip: set[str] = set()  # only the tables that apply are written
    if result.planning is not None:
        plan = pd.concat(
            {m: planning_table(result, m) for m in ("msee_cm2", "coverage95", "nll")},
            names=["metric"],
        )
        plan.to_csv(folder / "planning.csv")
    else:
        skip.add("planning.csv")
    body = body_long(result)
    if len(body):
        body.to_csv(folder / "body.csv", index=False)
    else:
        skip.add("body.csv")
    regret = result.regret_table()
    if len(regret):
        regret.to_csv(folder / "regret.csv", index=False)
    else:
        skip.add("regret.csv")
    return [f for f in REPORT_FILES if f not in skip]


def body_table(
    result: EvaluationResult,
    metrics: tuple[str, ...] = ("mpjpe_cm", "coverage95"),
    joint: str | None = "all",
) -> pd.DataFrame:
    """The whole-body scores: rows (metric, joint, method), columns horizons (mean over
    seeds); `joint` None keeps every joint group."""
    b = result.body_results()
    b = b[b.metric.isin(metrics)]
    if joint is not None:
        b = b[b.joint == joint]
    if b.empty:
        return pd.DataFrame()
    t = b.pivot_table(
        index=["dataset", "metric", "joint", "method"],
        columns="horizon",
        values="value",
        aggfunc="mean",
    )
    hs = sorted((c for c in t.columns if c != "all"), key=int)
    return t[hs + (["all"] if "all" in t.columns else [])]


def _previous_files(out: Path) -> list[str]:
    try:
        old = json.loads((out / MANIFEST).read_text())
        files = old.get("files", []) if isinstance(old, dict) else []
    except (OSError, ValueError):
        return []
    return [f for f in files if isinstance(f, str) and ".." not in Path(f).parts]


def write_reports(
    result: EvaluationResult,
    out: Path,
    *,
    figures: Callable[[Path], list[Path]] | None = None,
    manifest: dict[str, Any] | None = None,
) -> list[Path]:
    """Write the tables (and figures) into `out` atomically, with a manifest written last.

    Everything is first written into a hidden temporary folder inside `out`; then the
    previous run's manifest is removed, its files that this run does not write again are
    deleted (stale), the new files are moved into place, and ``manifest.json`` (the
    version, command line, seed, data checksums, wall time and the list of files) is
    written last. An interrupted run leaves either the old complete output or no
    manifest, never a mix that looks complete. A table or figure that fails leaves the raw
    tables in ``out/incomplete`` (:func:`_keep_raw`; the next complete write removes it).

    `figures` is called with the folder to draw the figures in (``figures/`` inside the
    temporary folder). Returns the paths written.
    """
    out = check_writable(out)
    had_output = (out / MANIFEST).is_file()
    tmp = Path(tempfile.mkdtemp(prefix=".nnrls-out-", dir=out))
    try:
        try:
            names = _write_tables(result, tmp)
            if figures is not None:
                for p in figures(tmp / "figures"):
                    names.append(p.relative_to(tmp).as_posix())
        except Exception as exc:  # the run is not lost: its raw tables are kept
            exc.add_note(_keep_raw(result, out, had_output))
            raise
        names = sorted(set(names))
        previous = _previous_files(out)
        (out / MANIFEST).unlink(missing_ok=True)
        for stale in set(previous) - set(names):
            (out / stale).unlink(missing_ok=True)
        for name in names:
            target = out / name
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / name, target)
        info = dict(manifest or {})
        info["files"] = names
        (tmp / MANIFEST).write_text(json.dumps(info, indent=2, default=str) + "\n")
        os.replace(tmp / MANIFEST, out / MANIFEST)
        if (out / INCOMPLETE).is_dir():  # an earlier failure's tables: superseded now
            shutil.rmtree(out / INCOMPLETE, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in names] + [out / MANIFEST]
