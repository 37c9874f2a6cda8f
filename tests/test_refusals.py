"""Refused calls change nothing (issue 23), for every predictor class, composites included.

The failures are injected *after* the call has changed state (the hook runs, then
raises), the hardest case for a guard: the predictor, its experts, inner filters,
counters, buffers and accumulators must all be exactly as before the call. Also here:
MEKF's one magnitude check and its refused ``batch_filter``, the groups of ``--segment``
segments, and the readers' file, line and field in their messages.
"""

from __future__ import annotations

import copy
import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nnrls.predictors import Predictor
from nnrls.predictors.body import BodyPredictor
from tests.predictor_zoo import (
    BODY_ZOO,
    ZOO,
    assert_same_state,
    body_positions,
    concrete_classes,
    positions,
    started,
)

_BUILT: dict[str, Any] = {}


def build(name: str) -> Any:
    """A fresh copy of the zoo's `name` (built once)."""
    if name not in _BUILT:
        if name in ZOO:
            _BUILT[name] = ZOO[name][1]()
        else:
            _BUILT[name] = BODY_ZOO[name][1]()
    return pickle.loads(pickle.dumps(_BUILT[name]))


class InjectedError(RuntimeError):
    """The failure a test injects."""


def fail_after(monkeypatch: pytest.MonkeyPatch, cls: type, name: str, after: int = 0) -> None:
    """Make ``cls.name`` run as usual, then raise on its call number `after` + 1 (so the
    call has changed state before it fails)."""
    original = getattr(cls, name)
    calls = [0]

    def hook(self: Any, *args: Any, **kwargs: Any) -> Any:
        out = original(self, *args, **kwargs)
        calls[0] += 1
        if calls[0] > after:
            raise InjectedError(f"{cls.__name__}.{name} failed")
        return out

    monkeypatch.setattr(cls, name, hook)


def unchanged(pred: Any, call: Any) -> None:
    """`call()` raises InjectedError; `pred` is then exactly as before (recursively, and as
    its pickle)."""
    before = copy.deepcopy(pred)
    raw = pickle.dumps(pred)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InjectedError):
            call()
    assert_same_state(before, pred, type(pred).__name__)
    assert pickle.dumps(pred) == raw


def test_the_zoo_holds_every_predictor_class() -> None:
    """Every concrete predictor class is swept (a new class needs a factory here)."""
    assert concrete_classes(Predictor) <= {cls for cls, _ in ZOO.values()}
    assert {c.__name__ for c in concrete_classes(BodyPredictor)} <= {
        cls for cls, _, _ in BODY_ZOO.values()
    }


NAMES = pytest.mark.parametrize("name", sorted(ZOO))


@NAMES
def test_observe_that_fails_after_changing_state_changes_nothing(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    pred = started(build(name))
    fail_after(monkeypatch, type(pred), "_observed")
    unchanged(pred, lambda: pred.observe(positions()[8]))


@NAMES
def test_an_expert_that_fails_leaves_the_composite_unchanged(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The last inner predictor fails after the others stepped (a leaf: itself)."""
    pred = started(build(name))
    inner: Any = pred
    while True:
        parts = getattr(inner, "experts", None) or getattr(inner, "components", None)
        if parts:
            inner = parts[-1]
        elif isinstance(getattr(inner, "base", None), Predictor):
            inner = inner.base
        else:
            break
    fail_after(monkeypatch, type(inner), "_observed")
    unchanged(pred, lambda: pred.observe(positions()[8]))


@NAMES
def test_adapt_that_fails_after_changing_state_changes_nothing(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    pred = started(build(name))
    P = positions()
    N = pred.n_past
    fail_after(monkeypatch, type(pred), "_adapt")
    target = P[[7 + h for h in pred.leads]].ravel()
    unchanged(pred, lambda: pred.adapt(P[8 - N : 8], target))


@NAMES
def test_run_trial_that_fails_midway_changes_nothing(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    pred = started(build(name))
    fail_after(monkeypatch, type(pred), "_observed", after=12)
    unchanged(pred, lambda: pred.run_trial(positions(T=25, seed=9), 2))


@NAMES
def test_start_that_fails_changes_nothing(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    pred = started(build(name))
    fail_after(monkeypatch, type(pred), "_start")
    unchanged(pred, lambda: pred.start(2))


@NAMES
def test_forecast_that_fails_changes_nothing(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    pred = started(build(name))
    assert pred.ready
    fail_after(monkeypatch, type(pred), "_forecast")
    unchanged(pred, pred.forecast)


def test_fit_that_fails_after_setting_the_noise_changes_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from nnrls.predictors import SemiAdaptivePredictor
    from tests.predictors.test_predictors import NET, TRAIN

    pred = started(SemiAdaptivePredictor(NET, F0="prior", reset="keep").fit(TRAIN))
    fail_after(monkeypatch, SemiAdaptivePredictor, "_new_filters")
    unchanged(pred, lambda: pred.fit(TRAIN[:2]))


@pytest.mark.parametrize("name", sorted(BODY_ZOO))
def test_body_run_trial_that_fails_midway_changes_nothing(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    pred = build(name)
    J = BODY_ZOO[name][2]
    pred.run_trial(body_positions(J, 20))  # state to keep (reset="keep": the bank)
    fail_after(monkeypatch, type(pred), "_observe", after=10)
    unchanged(pred, lambda: pred.run_trial(body_positions(J, 25)))


@pytest.mark.parametrize("name", sorted(BODY_ZOO))
def test_body_run_trial_refuses_a_huge_position(name: str) -> None:
    pred = build(name)
    J = BODY_ZOO[name][2]
    pred.run_trial(body_positions(J, 20))
    P = body_positions(J, 25)
    P[11, 0, 1] = 1e200
    raw = pickle.dumps(pred)
    with pytest.raises(ValueError, match="positions must be finite with magnitude"):
        pred.run_trial(P)
    assert pickle.dumps(pred) == raw


def test_a_step_guard_costs_little_next_to_the_step() -> None:
    """The fast path: a guarded observe saves the growing history by its length (not a
    copy of every frame) and keeps the network by reference."""
    from nnrls.predictors.guard import Snapshot

    pred = started(build("rls"), frames=25)
    snap = Snapshot(pred)
    saved = snap._root
    assert saved.lengths["_hist"][1] == 25  # by length
    assert saved.attrs["feature_map"] is pred.feature_map  # type: ignore[attr-defined]


# ----------------------------------------------------------------------------- MEKF


@pytest.mark.parametrize(
    "call",
    [
        pytest.param(lambda f: f.step(np.full(2, 1e200), np.zeros(4)), id="step-z"),
        pytest.param(lambda f: f.update(np.full(2, 1e200), np.zeros(4)), id="update-z"),
        pytest.param(lambda f: f.step(np.zeros(2), np.full(4, 1e200)), id="step-h"),
        pytest.param(lambda f: f.predict_measurement(np.full(4, 1e200)), id="forecast-h"),
        pytest.param(
            lambda f: f.batch_filter(np.array([[0.0, 0.0], [1e200, 0.0]]), np.zeros((2, 4))),
            id="batch-zs",
        ),
        pytest.param(
            lambda f: f.batch_filter(np.zeros((2, 2)), np.full((2, 4), -1e200)), id="batch-hs"
        ),
    ],
)
@pytest.mark.parametrize("policy", ["raise", "reset"])
def test_mekf_refuses_a_huge_finite_value_with_the_state_unchanged(call: Any, policy: str) -> None:
    """1e200 is refused by the one magnitude check, naming the argument, even under
    on_divergence='reset' (which used to reset the filter instead)."""
    from tests.bad_inputs_more import _mekf

    f = _mekf()
    f.on_divergence = policy
    before = copy.deepcopy(f)
    with pytest.raises(ValueError, match=r"(z|h|zs|hs) must be finite with magnitude at most"):
        call(f)
    assert_same_state(before, f, "MEKFFilter")


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("P0", 1e200),
        ("Q", 1e200),
        ("lr", 1e200),
        ("R", 1e200),
        ("output_scale", [1e200, 1.0]),
        ("output_matrix", [[1e200, 0.0], [0.0, 1.0]]),
    ],
)
def test_mekf_refuses_huge_parameters(option: str, value: Any) -> None:
    from nnrls.filters import MEKFFilter
    from tests.bad_inputs_more import _layers

    with pytest.raises(ValueError, match=option):
        MEKFFilter(_layers(), **{option: value})


def test_mekf_refuses_huge_layers() -> None:
    from nnrls.filters import MEKFFilter
    from tests.bad_inputs_more import _layers

    layers = _layers()
    layers[1][0][0, 0] = 1e200
    with pytest.raises(ValueError, match=r"layers\[1\] must be finite with magnitude"):
        MEKFFilter(layers)


def test_a_refused_mekf_batch_filter_restores_y_s_and_the_snapshots(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The third step of a batch diverges: y, S, x_prior, x_post, the state and the
    counters are as before the batch, not as after its second step."""
    from nnrls.filters import FilterDivergenceError, mekf
    from tests.bad_inputs_more import _mekf

    f = _mekf()
    original = mekf.mekf_step
    calls = [0]

    def step(c: Any, s: Any, z: Any, h: Any) -> Any:
        calls[0] += 1
        new, y, S, n = original(c, s, z, h)
        if calls[0] == 3:
            new = type(new)(new.x * np.nan, new.P, new.v, new.P_ema, new.has_v, new.has_p, new.k)
        return new, y, S, n

    monkeypatch.setattr(mekf, "mekf_step", step)
    before = copy.deepcopy(f)
    g = np.random.default_rng(8)
    with pytest.raises(FilterDivergenceError):
        f.batch_filter(g.normal(size=(4, 2)), g.normal(size=(4, 4)))
    assert_same_state(before, f, "MEKFFilter")


# ----------------------------------------------------------------------------- segments


def _takes(n_takes: int, T: int = 90) -> Any:
    from nnrls.data import Trajectory, TrajectorySet

    return TrajectorySet(
        [
            Trajectory(positions(T, seed=s), 1 + s % 2, f"take{s}", fps=30.0)
            for s in range(n_takes)
        ],
        "mine",
    )


@pytest.mark.parametrize("n_takes", [2, 3, 5])
def test_segments_of_one_take_never_sit_on_both_sides_of_a_fold(n_takes: int) -> None:
    from nnrls.data import trial_group
    from nnrls.data.recordings import split_segments
    from nnrls.evaluation.selection import fold_indices

    seg = split_segments(_takes(n_takes), 0.5, need=6)
    assert len(seg) == 6 * n_takes
    assert {trial_group(t) for t in seg} == {f"take{s}" for s in range(n_takes)}
    folds = fold_indices(seg, 5)
    assert folds
    for fit, held in folds:
        fit_takes = {seg[i].trial_id.split("#")[0] for i in fit}
        held_takes = {seg[i].trial_id.split("#")[0] for i in held}
        assert not fit_takes & held_takes, (fit_takes, held_takes)


def test_segments_keep_a_take_group_the_data_give(tmp_path: Path) -> None:
    from nnrls.data import Trajectory, TrajectorySet, trial_group
    from nnrls.data.recordings import split_segments

    ts = TrajectorySet(
        [Trajectory(positions(60, s), 1, f"t{s}", fps=30.0, meta={"group": "alice"})
         for s in range(2)]
    )  # fmt: skip
    assert {trial_group(t) for t in split_segments(ts, 0.5, need=6)} == {"alice"}


def test_train_data_segment_folds_group_by_take(tmp_path: Path) -> None:
    """The command line's path (``--data`` with ``--segment``) gives the segments their
    take's group."""
    import argparse

    from nnrls.cli_user import read_user_data
    from nnrls.data import trial_group

    csv = tmp_path / "mine.csv"
    _takes(3).to_pandas().to_csv(csv, index=False)
    options = {"fps": None, "joint": None, "unit": None, "labels": None, "resample": False}
    args = argparse.Namespace(
        data=str(csv), segment=0.5, n_past=3, horizon=3, lead_ms=None, **options
    )
    rec = read_user_data(args)
    groups = {t.trial_id: trial_group(t) for t in rec.trajectories}
    assert len(groups) == 18
    assert all(g == tid.split("#")[0] for tid, g in groups.items())


# ----------------------------------------------------------------------------- readers

BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Wrist
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 0 0 0 0 0 0 0 0
1 0 0 0 0 0 0 0 0
2 0 0 0 0 0 0 0 0
"""


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("1 0 0 0 0 0 0 0 0", "1 0 0 0 0 0 0 abc 0",
         r"line 20: frame 2, joint Wrist, channel Xrotation: 'abc'"),
        ("2 0 0 0 0 0 0 0 0", "2 1e200 0 0 0 0 0 0 0",
         r"line 21: frame 3, joint Hips, channel Yposition: '1e200'"),
        ("1 0 0 0 0 0 0 0 0", "1 0 0 nan 0 0 0 0 0",
         r"line 20: frame 2, joint Hips, channel Zrotation"),
        ("Frame Time: 0.0333333", "Frame Time: -0.1", r"line 18: Frame Time must be positive"),
        ("OFFSET 0 10 0", "OFFSET 0 x 0", r"line 8: OFFSET must be a number"),
        ("1 0 0 0 0 0 0 0 0", "1 0 0 0 0 0 0 0", r"line 20: frame 2 has 8 values"),
    ],
)  # fmt: skip
def test_bvh_errors_name_the_file_line_and_field(
    tmp_path: Path, old: str, new: str, match: str
) -> None:
    from nnrls.data import read_bvh_joints

    path = tmp_path / "take.bvh"
    path.write_text(BVH.replace(old, new, 1))
    read_bvh_joints(_ok(tmp_path))
    with pytest.raises(ValueError, match=r"take\.bvh, " + match):
        read_bvh_joints(path)


def _ok(tmp_path: Path) -> Path:
    p = tmp_path / "ok.bvh"
    p.write_text(BVH)
    return p


ASF = """:version 1.10
:name tiny
:units
  mass 1.0
  length 0.45
  angle deg
:root
  order TX TY TZ RX RY RZ
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    id 1
    name arm
    direction 0 1 0
    length 5
    axis 0 0 0 XYZ
    dof rx ry rz
  end
:hierarchy
  begin
    root arm
  end
"""
AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 0 0 0 0 0 0
arm 0 0 0
2
root 1 0 0 0 0 0
arm 0 10 0
"""


@pytest.mark.parametrize(
    ("which", "old", "new", "match"),
    [
        ("asf", "direction 0 1 0", "direction 0 nan 0", r"tiny\.asf, line 16, field direction"),
        ("asf", "length 5", "length abc", r"tiny\.asf, line 17, field length: 'abc'"),
        ("asf", "length 0.45", "length 0", r"tiny\.asf, line 5, field length"),
        ("asf", "root arm", "root leg", r"tiny\.asf, line 23: the hierarchy names unknown bone"),
        ("asf", "    name arm\n", "", r"tiny\.asf, line 19: the bone ends without name"),
        ("amc", "arm 0 10 0", "arm 0 x 0", r"take\.amc, line 8, bone 'arm': 'x' is not a number"),
        ("amc", "arm 0 10 0", "arm 0 1e200 0", r"take\.amc, line 8, bone 'arm': values must be"),
        ("amc", "arm 0 10 0", "arm 0 10", r"take\.amc, line 8, bone 'arm': 2 values, the"),
        ("amc", "arm 0 10 0", "leg 0 10 0", r"take\.amc, line 8: bone 'leg' is not in the"),
        ("amc", "arm 0 10 0", "arm 0 10 0\narm 1 1 1", r"take\.amc, line 9, bone 'arm': a second"),
    ],
)  # fmt: skip
def test_asf_amc_errors_name_the_file_line_and_field(
    tmp_path: Path, which: str, old: str, new: str, match: str
) -> None:
    from nnrls.data.readers import read_asf_amc

    asf, amc = tmp_path / "tiny.asf", tmp_path / "take.amc"
    asf.write_text(ASF)
    amc.write_text(AMC)
    assert len(read_asf_amc(asf, amc, joint="arm", clean=False)) == 2
    target = asf if which == "asf" else amc
    target.write_text(target.read_text().replace(old, new, 1))
    with pytest.raises(ValueError, match=match):
        read_asf_amc(asf, amc, joint="arm", clean=False)


@pytest.mark.parametrize(
    ("row", "match"),
    [
        ("a,1,0.1,1,0.5,reach",
         r"mine\.csv: column 'frame', line 3: trial 'a': frame 1 repeats \(first at line 2\)"),
        ("a,2.5,0.1,1,0.5,reach",
         r"mine\.csv: column 'frame', line 3: trial 'a': frame must hold integers"),
        ("a,2,0.1,1,0.5,wave", r"mine\.csv: column 'label', line 3: trial 'a': the label changes"),
        ("a,2,1e200,1,0.5,reach", r"mine\.csv: column 'x', line 3: magnitude above"),
    ],
)  # fmt: skip
def test_csv_errors_name_the_file_line_and_column(tmp_path: Path, row: str, match: str) -> None:
    from nnrls.data import read_csv

    path = tmp_path / "mine.csv"
    path.write_text(
        "trial,frame,x,y,z,label\na,1,0.0,1,0.5,reach\n" + row + "\na,3,0.2,1,0.5,reach\n"
    )
    with pytest.raises(ValueError, match=match):
        read_csv(path, fps=30.0)


def test_a_forecast_beyond_any_position_is_refused_not_returned_as_valid() -> None:
    """With lam2=0 (a constant gain) and a gain too large for the features, the adapted
    forecasts grew to 1e69 m and more, each marked valid: now the forecast that passes
    1e30 m raises FilterDivergenceError, naming the settings to check."""
    from nnrls.filters.errors import FilterDivergenceError
    from nnrls.predictors import SemiAdaptivePredictor
    from tests.predictors.test_predictors import NET, TRAIN

    with pytest.warns(UserWarning, match="lam2=0"):
        pred = SemiAdaptivePredictor(NET, var_w=1e-4, lam2=0).fit(TRAIN)
    with pytest.raises(FilterDivergenceError, match=r"reaches .* m \(beyond 1e\+30\).*lam2"):
        pred.run_trial(TRAIN[0].positions, TRAIN[0].label)
