"""The commands on a user's recordings: ``nnrls train --data`` and ``nnrls predict``, and
the reading of ``--data`` that ``nnrls evaluate`` shares.

Every failure a user can cause is a :class:`~nnrls.cli.UsageError` (one line, exit 2)
raised before any output is written; outputs are written to a temporary file and moved
into place, so that a failed or interrupted run leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .cli import UsageError

__all__ = [
    "check_output",
    "cmd_predict",
    "fit_user_data",
    "need_frames",
    "read_user_data",
    "run_options",
]


def run_options(args: argparse.Namespace) -> dict[str, Any]:
    """The options that ``evaluate`` and ``train --data`` pass on alike."""
    keys = ("quick", "seed", "folds", "n_past", "horizon")
    return {k: getattr(args, k) for k in keys}


def need_frames(args: argparse.Namespace, ts: Any = None) -> int:
    """Frames a trial or segment needs: one window of N past positions and the farthest
    lead time (M, or the farthest --lead-ms at --fps, else at the rate of the trials
    `ts`)."""
    far = int(args.horizon)
    fps = getattr(args, "fps", None) or next((t.fps for t in ts or [] if t.fps), None)
    if getattr(args, "lead_ms", None) and fps:
        import warnings

        from .data.windows import leads_from_ms

        with warnings.catch_warnings():  # said once, where the lead times are set
            warnings.simplefilter("ignore")
            far = leads_from_ms(args.lead_ms, float(fps))[-1]
    return int(args.n_past) + far


def train_leads(args: argparse.Namespace, ts: Any) -> Any:
    """The lead times of ``train --data``: --lead-ms at the data's frame rate, else M."""
    if getattr(args, "lead_ms", None) is None:
        return args.horizon
    rates = sorted({float(t.fps) for t in ts if t.fps})
    if not rates:
        raise UsageError("--lead-ms needs the data's frame rate: give --fps")
    if max(rates) / min(rates) > 1.001:
        raise UsageError(f"--lead-ms needs one frame rate, the trials have {rates}")
    from .data.windows import leads_from_ms

    return leads_from_ms(args.lead_ms, rates[0])


def read_user_data(
    args: argparse.Namespace,
    *,
    label_names: Mapping[int, str] | None = None,
    fps: float | None = None,
) -> Any:
    """``--data`` (and its options) as :class:`~nnrls.data.recordings.Recordings`; `fps`
    is the frame rate to assume when neither the file nor ``--fps`` gives one."""
    import warnings

    from .data.recordings import read_recordings, split_segments

    with warnings.catch_warnings(record=True) as said:  # shown unless refused below
        warnings.simplefilter("always")
        try:
            rec = read_recordings(
                args.data,
                fps=args.fps,
                default_fps=fps,
                joint=args.joint,
                unit=args.unit,
                labels=args.labels,
                resample=args.resample,
                label_names=label_names,
            )
            if getattr(args, "segment", None) is not None:
                ts = split_segments(rec.trajectories, args.segment, need=need_frames(args))
                rec = type(rec)(ts, rec.files)
        except (OSError, ValueError) as exc:
            raise UsageError(str(exc)) from exc
    if getattr(args, "unit", None) is None:  # positions no room holds, unless the unit is given
        from .data.glitches import UnitHintWarning, unit_hint

        far = [t for t in rec.trajectories if unit_hint(t.positions)]
        if far:  # one line, not a warning a trial before it
            n = len(rec.trajectories)
            raise UsageError(
                f"{args.data}: {len(far)} of {_plural(n, 'trial')} (the first {far[0].trial_id}"
                f"): {unit_hint(far[0].positions)}; or give --unit 1 to read them as metres"
            )
        hinted = [w for w in said if issubclass(w.category, UnitHintWarning)]
        if hinted:  # reached beyond 50 m before the impossible frames were trimmed
            raise UsageError(
                f"{args.data}: {_plural(len(hinted), 'trial')} lost frames as impossible, "
                f"reaching beyond 50 m ({hinted[0].message}); or give --unit 1 to read "
                "them as metres"
            )
    for w in said:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return rec


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def check_trials(ts: Any, minimum: int, what: str, args: argparse.Namespace) -> None:
    """Refuse fewer than `minimum` trials, or trials none of which holds one window and
    its target, with the remedy (``--segment``, a shorter history or lead)."""
    need = need_frames(args, ts)
    if len(ts) == 0:
        raise UsageError(
            f"no trial of {args.data} holds a valid frame (see the warnings above: check the "
            "unit, metres, with --unit, and the columns)"
        )
    folds = getattr(args, "folds", None)
    if folds is not None and folds > len(ts):
        raise UsageError(
            f"--folds {folds} needs at least {folds} trials (each fold holds whole ones), "
            f"{args.data} holds {_plural(len(ts), 'trial')}: give fewer folds (2 at the "
            "least), more recordings, or cut them into segments with --segment SECONDS"
        )
    if len(ts) >= minimum:
        longest_trial = max(len(t) for t in ts)
        if longest_trial < need:
            raise UsageError(
                f"{what} needs trials of at least {need} frames (N = {args.n_past} past frames "
                f"and the farthest lead), the longest of {args.data} has {longest_trial}: give "
                "a shorter --n-past or lead time, or longer recordings"
            )
        return
    frames = sum(len(t) for t in ts)
    rate = next((t.fps for t in ts if t.fps), 30.0)
    longest = frames / minimum / rate
    remedy = (
        f"cut it into segments with --segment SECONDS (at most {longest:.3g} s gives "
        f"{minimum}; each needs at least {need} frames, {need / rate:.3g} s)"
        if frames >= minimum * need
        else f"the data hold {_plural(frames, 'frame')}; {minimum} trials of {need} frames are "
        "needed"
    )
    raise UsageError(
        f"{what} needs at least {_plural(minimum, 'trial')}, {args.data} holds "
        f"{_plural(len(ts), 'trial')}: give more recordings, or {remedy}"
    )


def check_output(path: str, option: str) -> Path:
    """Refuse an output file that cannot be written (under a file, a folder) at once."""
    p = Path(path)
    if not str(path).strip():
        raise UsageError(f"{option} must name a file, got an empty string")
    if p.is_dir():
        raise UsageError(f"{option} {path} is a folder; give a file name")
    probe = p.parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(
            f"{option} {path} lies under a file, {probe}: give a path in a folder (or "
            "remove or rename that file)"
        )
    try:  # as the writer will: a temporary file beside the output (access() says yes
        # for root even where nothing can be made, as in /proc)
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".nnrls-probe-"):
            pass
    except OSError as exc:
        raise UsageError(
            f"{option} {path}: cannot write into {probe} ({exc.strerror}); give a path in a "
            "folder you can write"
        ) from exc
    return p


def note_replacing(path: Path, option: str) -> None:
    """Say that an existing output is about to be replaced (as cp would, but not without
    a word): called just before the write, so no note precedes a refusal."""
    if path.exists():
        print(f"note: {option} {path} exists and is replaced", file=sys.stderr)


def fit_user_data(args: argparse.Namespace, log: Any, progress: bool) -> int:
    """``nnrls train --data PATH --out MODEL``."""
    from .evaluation.fit import fit_method

    out = check_output(args.out, "--out")
    rec = read_user_data(args)
    ts = rec.trajectories
    check_trials(ts, 2, f"fitting {args.method}", args)
    rates = sorted({float(t.fps) for t in ts if t.fps})
    if rates and rates[-1] > 1.001 * rates[0]:
        _warn(
            f"the trials are at {_rates(rates)} fps: lead times and windows are frames, which "
            "are different times at each rate (resample the recordings to one rate)"
        )
    if log:
        log(f"fitting {args.method} on {_plural(len(ts), 'trial')} ({ts.n_frames} frames) "
            f"of {args.data}")  # fmt: skip
    try:
        options = {**run_options(args), "horizon": train_leads(args, ts), "jobs": args.jobs}
        pred = fit_method(ts, args.method, epochs=args.epochs, progress=progress, log=log,
                          **options)  # fmt: skip
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    from .data.recordings import sha256
    from .predictors.persist import model_parts

    sel = getattr(pred, "selection", None)
    meta: dict[str, Any] = {
        "trained_on": str(args.data),
        "files_sha256": {str(f): sha256(f) for f in rec.files},
        "trials": len(ts),
        "label_names": {str(k): v for k, v in ts.label_names.items()},
        "method": args.method,
        "fps": sorted({float(t.fps) for t in ts if t.fps}),
        "joint": args.joint,
        "segment_seconds": args.segment,
    }
    if sel is not None:
        meta["selection"] = {
            "candidate": sel.candidate,
            "adaptation": sel.adaptation.label,
        }
    note_replacing(out, "--out")
    path = pred.save(out, meta=meta)
    from .data.windows import lead_ms

    at = (f" = {', '.join(f'{v:g}' for v in lead_ms(pred.leads, pred.fitted_fps))} ms"
          if pred.fitted_fps else " (trials at several rates: no one time in ms)")  # fmt: skip
    print(
        f"wrote {path}: {args.method} (N = {pred.n_past}, lead times {list(pred.leads)} "
        f"frames{at})"
    )
    if any(ts.label_names.values()):
        from .predictors.labels import describe_table

        print(f"labels: {describe_table(ts.label_names)}")
    if sel is not None:
        grouped = any("group" in t.meta for t in ts)
        unit = "group (the group column, or a segment's recording)" if grouped else "trial"
        print(
            f"selected: network {sel.candidate}, adaptation {sel.adaptation.label} "
            f"(folds of whole groups: by {unit})"
        )
    kept = sorted({f"{type(o).__name__} ({o.reset})" for o in model_parts(pred)
                   if getattr(o, "reset", None) in ("keep", "label")})  # fmt: skip
    if kept:
        print(
            "carried from trial to trial by predict: the state of "
            + ", ".join(kept)
            + " (a file's trials run in its order)"
        )
    return 0


def _recordings(data: str) -> bool:
    """Whether `data` names BVH or AMC files (which need a joint), not CSV files."""
    from .data.recordings import _files

    try:
        return any(f.suffix.lower() != ".csv" for f in _files(Path(data)))
    except (OSError, ValueError):  # read_user_data says what is wrong with it
        return False


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (existing or not)."""
    try:
        return (a.exists() and b.exists() and a.samefile(b)) or a.resolve() == b.resolve()
    except OSError:
        return False


def _rates(rates: list[float]) -> str:
    """Frame rates as a user reads them: ``30`` or ``29.97 and 120`` (no float noise, each
    rate once)."""
    shown = list(dict.fromkeys(f"{r:.6g}" for r in rates))
    return " and ".join(shown)


def _warn(text: str) -> None:
    print(f"nnrls: warning: {text}", file=sys.stderr)


def cmd_predict(args: argparse.Namespace) -> int:
    """``nnrls predict``: forecasts of a saved predictor over --data, frame by frame."""
    import pandas as pd

    from .data.readers import check_fps, same_rate
    from .predictors import load_predictor
    from .predictors.persist import read_header

    out = check_output(args.out, "--out")
    save = check_output(args.save_model, "--save-model") if args.save_model else None
    if save is not None and _same_file(save, out):
        raise UsageError(f"--save-model {save} is the --out file: give another file name")
    inputs = {"--data": Path(args.data), "--model": Path(args.model)}
    for option, path in (("--out", out), ("--save-model", save)):
        same = [k for k, v in inputs.items() if path is not None and _same_file(path, v)]
        if same:
            raise UsageError(f"{option} {path} is the {same[0]} input: give another file name")
    try:
        pred = load_predictor(args.model)
        meta = read_header(args.model).get("meta", {})
    except (OSError, ValueError, RuntimeError) as exc:  # RuntimeError: cannot run here
        raise UsageError(str(exc)) from exc
    if pred.fitted_fps is not None:  # in the checked state (the header's meta is not)
        trained = [pred.fitted_fps]
    else:  # an older model: the header's rates, checked
        try:
            trained = sorted({check_fps(f) for f in meta.get("fps", [])})
        except (TypeError, ValueError) as exc:
            raise UsageError(
                f"{args.model}: its header's frame rate is not valid ({exc})"
            ) from exc
    model_fps = trained[0] if len(trained) == 1 else None
    table = pred.labels
    joint = meta.get("joint")
    if args.joint is None and isinstance(joint, str) and joint and _recordings(args.data):
        args.joint = joint  # a BVH or AMC file: the joint the model was trained on
        print(f"note: forecasting {joint}, the model's joint (--joint NAME for another)",
              file=sys.stderr)  # fmt: skip
    rec = read_user_data(args, label_names=table, fps=model_fps)
    ts = rec.trajectories
    if isinstance(joint, str) and args.joint is not None and args.joint != joint:
        _warn(f"--joint {args.joint}: the model was trained on {joint}; its forecasts assume "
              f"that joint's motion (give --joint {joint}, or train on {args.joint})")  # fmt: skip
    rates = sorted({float(t.fps) for t in ts if t.fps})
    off = [r for r in rates if trained and not any(same_rate(r, f) for f in trained)]
    if off:
        some = "" if len(rates) == len(off) else "trials of "
        _warn(
            f"{some}{args.data} {'are' if some else 'is'} at {_rates(off)} fps, the model was "
            f"trained at {_rates(trained)} "
            "fps: its forecasts assume the training rate (resample the recordings, or train "
            "a model at their rate)"
        )
    if table is None and any(t.label_name for t in ts):
        _warn(
            "the model has no label table (it was saved without one, set_labels, or by an "
            "older nnrls): the label names were numbered in "
            "sorted order, which need not be the numbers it was trained with"
        )
    numbered = any(t.meta.get("label_given") == "number" for t in ts)
    if table is not None and any(table.values()) and numbered:
        from .predictors.labels import describe_table

        known = describe_table(table)
        used = ", ".join(str(v) for v in sorted({int(t.label) for t in ts}))
        _warn(
            f"{args.data} labels its trials by number ({used}), the model by name ({known}): "
            "the numbers are taken as the model's (give the names to match them by name)"
        )
    unlabeled = args.labels is None and all(Path(f).suffix.lower() != ".csv" for f in rec.files)
    if table is not None and len(table) >= 2 and unlabeled:
        used = ", ".join(f"{k} {table.get(k, '')!r}" for k in sorted({int(t.label) for t in ts}))
        known = ", ".join(repr(v) for v in table.values())
        _warn(
            f"{args.data} gives no labels (--labels CSV|PATTERN names them): its trials run "
            f"as the model's label {used}, of {len(table)} ({known})"
        )
    from .data.windows import lead_ms

    rows = []
    iu = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    from .filters.errors import FilterDivergenceError

    resampled = [t.trial_id for t in ts if t.meta.get("resampled")]
    if resampled:
        _warn(
            f"{_plural(len(resampled), 'trial')} resampled to one rate ({resampled[0]}, ...): "
            "their `frame` numbers the resampled frames from the first one; `t` gives each "
            "forecast's time on the file's clock (join on it)"
        )
    for tr in ts:
        ms = lead_ms(pred.leads, tr.fps)
        t0, rate = tr.start_time, tr.fps or 1.0
        named = table is not None and tr.label_name and tr.meta.get("label_given") != "number"
        pred.start(tr.label_name if named else tr.label)
        for k, p in enumerate(tr.positions):
            try:
                pred.observe(p)
                if not pred.ready:
                    continue
                mean, cov = pred.forecast()
            except FilterDivergenceError as exc:
                raise UsageError(
                    f"the model diverged on trial {tr.trial_id} at frame {tr.first_frame + k} "
                    f"of {args.data}, nothing was written: {exc} (check the data's unit, "
                    "--unit, or refit the model with its default settings)"
                ) from exc
            for b, h in enumerate(pred.leads):
                sl = slice(3 * b, 3 * b + 3)
                C = cov[sl, sl]
                rows.append(
                    [
                        tr.trial_id,
                        tr.first_frame + k,
                        t0 + k / rate,
                        h,
                        ms[b],
                        *mean[sl],
                        *(C[i, j] for i, j in iu),
                    ]
                )
    cols = ["trial", "frame", "t", "horizon", "lead_ms", "x", "y", "z",
            "cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz"]  # fmt: skip
    df = pd.DataFrame(rows, columns=cols)
    if df.empty:
        raise UsageError(
            f"no forecast could be made: the {_plural(len(ts), 'trial')} of {args.data} "
            f"{'is' if len(ts) == 1 else 'are'} shorter than the {pred.n_past} frames the "
            "model needs, or hold no valid frame (see the warnings); nothing was written"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    note_replacing(out, "--out")
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        df.to_csv(tmp, index=False)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    print(
        f"wrote {out}: {len(df)} rows ({_plural(len(ts), 'trial')}, "
        f"{_plural(pred.n_leads, 'lead time')} a frame)"
    )
    if save is not None:
        note_replacing(save, "--save-model")
        print(f"wrote {pred.save(save)} (with the state adapted on these trials)")
    return 0
