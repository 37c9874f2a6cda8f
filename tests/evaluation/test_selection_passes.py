"""The selection's shared passes: the grid in one bank pass, the aggregations replayed."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nnrls.data import Trajectory, TrajectorySet
from nnrls.evaluation.grid_pass import grid_msee
from nnrls.evaluation.selection import (
    GRID,
    Adaptation,
    _msee_cm2,
    _run,
    gain_unit,
    selected_network_predictor,
)
from nnrls.features import MLPFeatureMap


def _net(leads: tuple[int, ...], targets: str, seed: int) -> MLPFeatureMap:
    g = np.random.default_rng(seed)
    L = len(leads)
    norm: dict[str, Any] = {}
    if targets != "absolute":
        norm = {"targets": targets, "input_mean": g.normal(0, 0.1, 11),
                "input_scale": 1.0 + g.random(11)}  # fmt: skip
    return MLPFeatureMap(
        [(g.normal(0, 0.5, (11, 6)), g.normal(0, 0.1, 6))],
        (g.normal(0, 0.1, (6, 3 * L)), np.zeros(3 * L)),
        lead_times=leads,
        **norm,
    )


def _trials(seed: int, missing: bool) -> TrajectorySet:
    g = np.random.default_rng(seed)
    out = []
    for i, T in enumerate((60, 4, 45, 9, 80)):  # 4: shorter than a window and its leads
        t = np.arange(T)[:, None] * 0.05
        P = np.hstack([np.sin(t + i), np.cos(1.3 * t), 0.1 * t]) + g.normal(0, 0.01, (T, 3))
        if missing and T > 20:
            P[g.choice(T, 4, replace=False)] = np.nan
        out.append(Trajectory(P, label=1 + i % 2, trial_id=f"t{i}"))
    return TrajectorySet(out, "x")


@pytest.mark.parametrize("leads", [(1, 2, 3), (2, 5)])
@pytest.mark.parametrize("missing", [False, True])
@pytest.mark.parametrize("targets", ["absolute", "offset"])
def test_the_bank_pass_equals_the_loop(
    leads: tuple[int, ...], missing: bool, targets: str
) -> None:
    net = _net(leads, targets, seed=len(leads))
    fit, held = _trials(1, False), _trials(2, missing)
    grid = list(GRID) + [Adaptation(100.0, 0.95, "keep")]

    def loop(a: Adaptation) -> float:
        return _msee_cm2(_run(selected_network_predictor(net, a, fit, msee="off"), held))

    calls: list[Adaptation] = []

    def fallback(a: Adaptation) -> float:
        calls.append(a)
        return loop(a)

    got = grid_msee(net, grid, gain_unit(net, fit), held, fallback)
    want = [loop(a) for a in grid]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert calls == []  # every filter stayed healthy: no setting was run the loop's way
    assert len(set(np.round(want, 12))) > 5  # the settings do differ


def test_a_filter_that_fails_its_check_is_handed_to_the_fallback() -> None:
    """The wiring of a health failure: the setting goes to `fallback` (the loop's way,
    whose divergence policy then applies; in the selection a unit this large is refused
    by the predictor itself)."""
    net = _net((1, 2), "absolute", seed=3)
    held = _trials(2, False)
    grid = [Adaptation(0.1, 0.99, "keep"), Adaptation(1.0, 0.99, "trial")]
    calls: list[Adaptation] = []

    def fallback(a: Adaptation) -> float:
        calls.append(a)
        return -1.0

    # a gain unit so large that the forecasts overflow: every filter fails its check
    got = grid_msee(net, grid, 1e305, held, fallback)
    assert got == [-1.0, -1.0] and calls == grid


@pytest.mark.parametrize(
    ("setting", "label", "match"),
    [
        (Adaptation(0.1, 0.99, "label"), 1, "reset must be 'trial' or 'keep'"),
        (Adaptation(0.1, 1.5, "keep"), 1, r"lam1 must be in \(0, 1\]"),
        (Adaptation(-1.0, 0.99, "keep"), 1, "gain >= 0"),
        (Adaptation(0.1, 0.99, "keep"), 2 * 10**6, "label must be an integer within"),
    ],
)
def test_what_the_predictor_refuses_the_bank_refuses(
    setting: Adaptation, label: int, match: str
) -> None:
    net = _net((1, 2), "absolute", seed=3)
    held = TrajectorySet([Trajectory(_trials(2, False)[0].positions, label, "t")], "x")
    with pytest.raises(ValueError, match=match):
        grid_msee(net, [setting], 1.0, held, lambda a: 0.0)


def test_a_fold_without_a_complete_row_scores_nan_without_the_loop() -> None:
    net = _net((1, 2, 3), "absolute", seed=3)
    short = TrajectorySet([Trajectory(np.zeros((5, 3)), 1, "t")], "x")
    got = grid_msee(net, GRID, 1.0, short, lambda a: pytest.fail("no fallback expected"))
    assert len(got) == len(GRID) and all(np.isnan(got))


@pytest.mark.parametrize("setting", [("boa", "keep"), ("ml-poly", "label")])
def test_an_aggregation_of_replayed_experts_equals_the_live_one(setting: tuple[str, str]) -> None:
    """The aggregation settings share their experts' recorded runs: replayed, the
    aggregation's forecasts and weights are those of the live experts, bitwise."""
    import copy

    from nnrls.evaluation.agg_selection import _Replay, record_expert
    from nnrls.predictors import (
        AggregatePredictor,
        ConstantVelocityPredictor,
        KalmanPredictor,
        SemiAdaptivePredictor,
    )

    fit, held = _trials(1, False), _trials(2, True)
    net = _net((1, 2, 3), "absolute", seed=4)
    parts = [
        SemiAdaptivePredictor(net, reset="keep").fit(fit),
        KalmanPredictor("cv").fit(fit),
        ConstantVelocityPredictor().fit(fit),
    ]
    method, reset = setting
    live = AggregatePredictor(parts, method=method, reset=reset)  # type: ignore[arg-type]
    tracks = [record_expert(copy.deepcopy(p), held) for p in parts]
    replays = [_Replay(p, t) for p, t in zip(parts, tracks, strict=True)]
    replay = AggregatePredictor(replays, method=method, reset=reset)  # type: ignore[arg-type]
    for tr in held:
        a, b = live.run_trial(tr.positions, tr.label), replay.run_trial(tr.positions, tr.label)
        np.testing.assert_array_equal(a.means, b.means)
        np.testing.assert_array_equal(a.covs, b.covs)
        np.testing.assert_array_equal(live.weights, replay.weights)
    np.testing.assert_array_equal(live.regret().regret, replay.regret().regret)
    with pytest.raises(ValueError, match="only 5 trials were recorded"):
        replay.run_trial(held[0].positions, held[0].label)
    with pytest.raises(TypeError, match="cannot be calibrated"):  # it returns them as recorded
        replays[0].calibrate(np.ones(3))
    # a replay refuses what it did not record: another protocol, label or length
    again = AggregatePredictor([_Replay(p, t) for p, t in zip(parts, tracks, strict=True)])
    with pytest.raises(ValueError, match="causal protocol only"):
        again.run_trial(held[0].positions, held[0].label, protocol="apriori")
    with pytest.raises(ValueError, match="recorded with label 1, not 2"):
        again.run_trial(held[0].positions, 2)
    with pytest.raises(ValueError, match="was recorded with 60 frames"):
        again.run_trial(np.vstack([held[0].positions, held[0].positions[:3]]), 1)
    again.run_trial(held[0].positions[:30], 1)
    with pytest.raises(ValueError, match="trial 0 was recorded with 60 frames, 30 were"):
        again.run_trial(held[1].positions, held[1].label)
