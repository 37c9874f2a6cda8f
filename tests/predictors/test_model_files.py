"""Model files hold data, not code: npz + JSON, validated on load, versioned (issue 23)."""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nnrls.predictors import KalmanPredictor, Predictor, SemiAdaptivePredictor
from nnrls.predictors.persist import FORMAT_VERSION, _digest, load_predictor, read_header
from tests.predictors.test_predictors import NET, TRAIN, wiggle


def rls() -> SemiAdaptivePredictor:
    return SemiAdaptivePredictor(NET, F0=10.0).fit(TRAIN)


def rewrite(path: Path, edit_state: Any = None, edit_header: Any = None, **arrays: Any) -> None:
    """Rewrite a model file with an edited state tree, header or arrays (and a valid
    checksum, so that the check under test is the one that answers)."""
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    state = json.loads(members.pop("state.json"))
    header = json.loads(members.pop("header.json"))
    if edit_state:
        state = edit_state(state)
    for key, a in arrays.items():
        import io

        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.asarray(a), allow_pickle=True)
        members[f"{key}.npy"] = buf.getvalue()
    body = json.dumps(state).encode()
    header["sha256"] = _digest(body, {n: d for n, d in members.items() if n.endswith(".npy")})
    if edit_header:
        header = edit_header(header)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("header.json", json.dumps(header))
        z.writestr("state.json", body)
        for n, d in members.items():
            z.writestr(n, d)


def nodes(tree: Any) -> list[dict[str, Any]]:
    out = []
    if isinstance(tree, dict):
        out.append(tree)
        for v in tree.values():
            out += nodes(v)
    elif isinstance(tree, list):
        for v in tree:
            out += nodes(v)
    return out


def test_a_model_file_is_an_npz_of_arrays_and_json(tmp_path: Path) -> None:
    path = rls().save(tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as npz:
        names = npz.files
        assert {"header.json", "state.json"} <= set(names)
        assert not [n for n in names if n.endswith(".pkl")]
        for n in names:
            npz[n]  # every member reads without pickles
    header = read_header(path)
    assert header["format"] == "nnrls-predictor" and header["format_version"] == FORMAT_VERSION


def test_loading_never_unpickles(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = rls().save(tmp_path / "m.npz")

    def refuse(*a: Any, **k: Any) -> Any:
        raise AssertionError("pickle used while loading")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    back = load_predictor(path)
    a, b = rls().run_trial(wiggle(5), 1), back.run_trial(wiggle(5), 1)
    np.testing.assert_array_equal(a.means, b.means)


@pytest.mark.parametrize("name", ["os:system", "builtins:eval", "subprocess:Popen"])
def test_a_file_naming_foreign_code_is_refused(tmp_path: Path, name: str) -> None:
    path = rls().save(tmp_path / "m.npz")

    def edit(state: Any) -> Any:
        for n in nodes(state):
            if n.get("$") == "object" and n["class"].endswith("RLSPAAConfig"):
                n["class"] = name
        return state

    rewrite(path, edit)
    with pytest.raises(ValueError, match="not an allowed nnrls one"):
        load_predictor(path)


def test_a_class_that_no_longer_exists_is_named_without_an_absolute_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    rls().save("m.npz")

    def edit(state: Any) -> Any:
        state["class"] = "nnrls.predictors.semi_adaptive:GonePredictor"
        return state

    rewrite(Path("m.npz"), edit)
    with pytest.raises(ValueError) as info:
        load_predictor("m.npz")
    msg = str(info.value)
    assert "GonePredictor" in msg and "does not have" in msg and str(tmp_path) not in msg


def test_a_newer_format_is_refused_with_the_remedy(tmp_path: Path) -> None:
    path = rls().save(tmp_path / "m.npz")
    rewrite(path, edit_header=lambda h: {**h, "format_version": FORMAT_VERSION + 1})
    with pytest.raises(ValueError, match=r"upgrade nnrls \(pip install -U nnrls\)"):
        load_predictor(path)


@pytest.mark.parametrize(
    "header",
    [[1, 2], {"format": "nnrls-predictor"}, {"format": "nnrls-predictor", "format_version": "2"}],
    ids=["not-an-object", "no-version", "version-as-text"],
)
def test_a_malformed_header_is_refused_clearly(tmp_path: Path, header: Any) -> None:
    path = tmp_path / "m.npz"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("header.json", json.dumps(header))
    with pytest.raises(ValueError, match="model file"):
        load_predictor(path)


def first_array(state: Any, shape_len: int) -> dict[str, Any]:
    return next(n for n in nodes(state) if n.get("$") == "array" and len(n["shape"]) == shape_len)


@pytest.mark.parametrize("kind", ["inf", "huge", "object", "shape", "dtype"])
def test_bad_arrays_are_refused(tmp_path: Path, kind: str) -> None:
    path = rls().save(tmp_path / "m.npz")
    with zipfile.ZipFile(path) as z:
        state = json.loads(z.read("state.json"))
    node = first_array(state, 2)
    key = node["key"]
    a = np.zeros(node["shape"])
    bad: dict[str, Any] = {
        "inf": np.full(node["shape"], np.inf),
        "huge": np.full(node["shape"], 1e200),
        "object": np.empty(node["shape"], dtype=object),
        "shape": np.zeros((node["shape"][0] + 1, node["shape"][1])),
        "dtype": a.astype(np.float32),
    }
    rewrite(path, **{key: bad[kind]})
    with pytest.raises(ValueError, match=r"m\.npz"):
        load_predictor(path)


def test_parts_that_do_not_fit_together_are_refused(tmp_path: Path) -> None:
    path = rls().save(tmp_path / "m.npz")
    with zipfile.ZipFile(path) as z:
        state = json.loads(z.read("state.json"))
    key = first_array(state, 2)["key"]
    shape: list[int] = []

    def edit(state: Any) -> Any:  # one matrix one row larger, consistently declared
        for n in nodes(state):
            if n.get("$") == "array" and n["key"] == key:
                n["shape"][0] += 1
                shape.extend(n["shape"])
        return state

    rewrite(path, edit)
    rewrite(path, **{key: np.ones(shape)})
    with pytest.raises(ValueError, match=r"cannot forecast|not valid: feature_map reads"):
        load_predictor(path)


@pytest.mark.parametrize("failure", ["oserror", "numba"])
def test_a_machine_that_cannot_run_a_sound_file_is_not_told_the_file_is_damaged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, failure: str
) -> None:
    path = rls().save(tmp_path / "m.npz")
    numba_error = type("NumbaError", (Exception,), {"__module__": "numba.core.errors"})

    def fail(*args: Any, **kwargs: Any) -> Any:  # as a compiler cache that cannot be written
        raise OSError("no locator available") if failure == "oserror" else numba_error("cache")

    monkeypatch.setattr(SemiAdaptivePredictor, "run_trial", fail)
    with pytest.raises(RuntimeError, match="the file is not at fault") as info:
        load_predictor(path)
    assert "damaged" not in str(info.value) and "NUMBA_CACHE_DIR" in str(info.value)


def old_pickle_file(pred: Predictor, path: Path) -> Path:
    """A model file as nnrls wrote it before format 2 (a pickle in a zip)."""
    payload = pickle.dumps(pred)
    header = {"format": "nnrls-predictor-1", "nnrls_version": "0.1.0",
              "class": "x", "name": pred.name, "n_past": 3, "horizon": 3,
              "sha256": hashlib.sha256(payload).hexdigest(), "meta": {}}  # fmt: skip
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("header.json", json.dumps(header))
        z.writestr("predictor.pkl", payload)
    return path


def test_old_pickles_are_refused_unless_allowed_then_resaved(tmp_path: Path) -> None:
    old = old_pickle_file(rls(), tmp_path / "old.npz")
    with pytest.raises(ValueError, match=r"allow_pickle=True"):
        load_predictor(old)
    pred = load_predictor(old, allow_pickle=True)
    new = pred.save(tmp_path / "new.npz")
    a, b = rls().run_trial(wiggle(6), 2), load_predictor(new).run_trial(wiggle(6), 2)
    np.testing.assert_array_equal(a.means, b.means)


def test_new_attributes_save_without_further_work(tmp_path: Path) -> None:
    pred: Any = KalmanPredictor("cv", q=1e-4, r=1e-4)
    pred.lead_frames = (1, 3, 5)
    pred.extra = {"a": [1, 2.5, None, float("nan")], 3: np.int64(4), "s": {1, 2}}
    back: Any = load_predictor(pred.save(tmp_path / "m.npz"))
    assert back.lead_frames == (1, 3, 5)
    assert back.extra["a"][:3] == [1, 2.5, None] and np.isnan(back.extra["a"][3])
    assert back.extra[3] == 4 and type(back.extra[3]) is np.int64 and back.extra["s"] == {1, 2}


def test_an_attribute_that_is_not_data_is_named_at_saving(tmp_path: Path) -> None:
    pred: Any = KalmanPredictor("cv", q=1e-4, r=1e-4)
    pred.hook = lambda x: x
    with pytest.raises(TypeError, match=r"KalmanPredictor\.hook"):
        pred.save(tmp_path / "m.npz")
    assert not os.listdir(tmp_path)  # nothing half-written


def test_a_file_from_before_n_resets_was_read_only_loads(tmp_path: Path) -> None:
    """Model files of 0.1.0 name the filter's reset count slot ``n_resets``."""
    path = rls().save(tmp_path / "m.npz")
    renamed = []

    def edit(state: Any) -> Any:
        for n in nodes(state):
            slots = n.get("slots")
            if isinstance(slots, dict) and "_n_resets" in slots:
                slots["n_resets"] = slots.pop("_n_resets")
                renamed.append(n.get("class"))
        return state

    rewrite(path, edit)
    assert renamed  # the file held a filter
    back: Any = load_predictor(path)
    assert [f.n_resets for f in back.filters] == [0]


@pytest.mark.parametrize("edit", ["nan-in-W", "leads-negative"])
def test_edited_parts_that_the_codec_lets_through_are_refused(tmp_path: Path, edit: str) -> None:
    path = rls().save(tmp_path / "m.npz")
    with zipfile.ZipFile(path) as z:
        state = json.loads(z.read("state.json"))
    if edit == "leads-negative":

        def change(state: Any) -> Any:
            for n in nodes(state):
                d = n.get("dict")
                if isinstance(d, dict) and "leads" in d:
                    d["leads"] = {"$": "tuple", "v": [-1, 2, 3]}
            return state

        rewrite(path, change)
        with pytest.raises(ValueError, match="lead times"):
            load_predictor(path)
        return
    key = next(
        n["key"] for n in nodes(state) if n.get("$") == "array" and n.get("shape") == [1, 9, 9]
    )
    with zipfile.ZipFile(path) as z:
        W = np.lib.format.read_array(io.BytesIO(z.read(f"{key}.npy")))
    W = W.copy()
    W[0, 0, 0] = np.nan
    rewrite(path, **{key: W})
    with pytest.raises(ValueError, match=r"state check|not valid|cannot forecast"):
        load_predictor(path)


def test_a_model_with_gapped_lead_times_loads(tmp_path: Path) -> None:
    from nnrls.data import generate_ti

    pred = KalmanPredictor(horizon=(2, 5)).fit(generate_ti(trials_per_class=2, seed=0))
    back: Any = load_predictor(pred.save(tmp_path / "m.npz"))
    assert back.leads == (2, 5)
    P = wiggle(3, T=30)
    np.testing.assert_array_equal(back.run_trial(P, 1).means, pred.run_trial(P, 1).means)


def kalman_file(tmp_path: Path) -> Path:
    from nnrls.data import generate_ti

    pred = KalmanPredictor("cv").fit(generate_ti(trials_per_class=2, seed=0))
    return Path(pred.save(tmp_path / "k.npz"))


@pytest.mark.parametrize(
    "edit",
    ["call-a-function", "deque-maxlen-text", "list-as-dict-key", "deep-nesting", "q-negative",
     "model-unknown", "object-through-an-import", "function-through-an-import"],
)  # fmt: skip
def test_re_signed_edits_are_refused_without_running_anything(tmp_path: Path, edit: str) -> None:
    path = kalman_file(tmp_path)
    marker = tmp_path / "WRITTEN.npz"

    def change(state: Any) -> Any:
        d = state["dict"]
        if edit == "call-a-function":  # a "named tuple" that is a function writing a file
            d["name"] = {"$": "namedtuple", "class": "nnrls.cli:main",
                         "v": [["benchmark", "--rounds", "1", "--out", str(marker)]]}  # fmt: skip
        elif edit == "deque-maxlen-text":
            d["extra"] = {"$": "deque", "id": 10**6, "v": [], "maxlen": "x"}
        elif edit == "list-as-dict-key":
            d["extra"] = {"$": "dict", "id": 10**6, "items": [[{"$": "list", "id": 10**6 + 1,
                                                                "v": []}, 1]]}  # fmt: skip
        elif edit == "deep-nesting":
            deep: Any = 1
            for _ in range(900):  # deeper than the decoder's recursion allows
                deep = [deep]
            d["extra"] = deep
        elif edit == "object-through-an-import":  # a ZipFile whose close ran os.system
            d["extra"] = {
                "$": "object",
                "id": 10**6,
                "class": "nnrls.predictors.persist:zipfile.ZipFile",
                "dict": {
                    "fp": f"touch {marker}",
                    "_writing": False,
                    "mode": "r",
                    "_fpclose": {"$": "name", "v": "nnrls.predictors.persist:os.system"},
                },
            }
        elif edit == "function-through-an-import":
            d["extra"] = {"$": "name", "v": "nnrls.predictors.persist:os.system"}
        elif edit == "model-unknown":  # ran as constant acceleration before
            d["model"] = "zzz"
        else:
            d["q"] = -1.0
        return state

    rewrite(path, change)
    with pytest.raises(
        ValueError, match="model must be one of" if edit == "model-unknown" else ""
    ):
        load_predictor(path)
    assert not marker.exists()


@pytest.mark.parametrize("name", sorted(__import__("tests.predictor_zoo").predictor_zoo.ZOO))
def test_every_predictor_class_saves_and_loads_with_its_options_rechecked(
    tmp_path: Path, name: str
) -> None:
    """Loading makes every predictor again from its options (edited ones are refused):
    no predictor as saved may fail that."""
    from tests.predictor_zoo import ZOO

    pred = ZOO[name][1]()
    back = load_predictor(pred.save(tmp_path / "m.npz"))
    P = wiggle(2, T=25)
    np.testing.assert_array_equal(back.run_trial(P, 1).means, pred.run_trial(P, 1).means)


@pytest.mark.parametrize(
    ("where", "value", "match"),
    [("q", 0.0, "q must be"), ("spread", -5.0, "spread"), ("min_history", 10**20, "min_history")],
)
def test_numeric_options_edited_out_of_range_are_refused(
    tmp_path: Path, where: str, value: Any, match: str
) -> None:
    path = kalman_file(tmp_path)

    def change(state: Any) -> Any:
        state["dict"][where] = value
        return state

    rewrite(path, change)
    with pytest.raises(ValueError, match=match):
        load_predictor(path)


def test_an_edited_count_of_passes_is_refused_not_run(tmp_path: Path) -> None:
    """The identifier's passes edited to 1e20 made loading hang (its check forecast ran
    them); the codec now sets attributes through a class's own kind checks."""
    from tests.predictor_zoo import ZOO

    path = Path(ZOO["identifier"][1]().save(tmp_path / "id.npz"))

    def change(state: Any) -> Any:
        state["dict"]["_filter"]["dict"]["passes"] = 10**20
        return state

    rewrite(path, change)
    with pytest.raises(ValueError, match=r"passes must be an integer in \[1, 1e6\]"):
        load_predictor(path)


@pytest.mark.parametrize(
    ("field", "value"), [("chi2", 1e-6), ("target", -1.0), ("n_warm", 10**20)]
)
def test_a_calibrator_edited_beyond_its_options_is_refused(
    tmp_path: Path, field: str, value: Any
) -> None:
    """What follows from the calibrator's options (its chi-square quantile, target, warm-up
    count) is checked against them: chi2 = 1e-6 made the ellipsoids 13,000 times larger."""
    from tests.predictor_zoo import ZOO

    path = Path(ZOO["conformal"][1]().save(tmp_path / "c.npz"))

    def change(state: Any) -> Any:
        state["dict"]["calibrator"]["dict"][field] = value
        return state

    rewrite(path, change)
    with pytest.raises(ValueError, match=f"{field} does not follow from its options"):
        load_predictor(path)


@pytest.mark.parametrize("method", ["nn-static", "const-velocity", "kalman-cv"])
def test_models_with_gapped_lead_times_load_as_made(tmp_path: Path, method: str) -> None:
    """Loading remakes a predictor from its options: with lead times (2, 5) its horizon
    option is the lead times, not the farthest one (which means 1..5)."""
    from nnrls.features import MLPFeatureMap
    from nnrls.predictors import ConstantVelocityPredictor, StaticNetworkPredictor

    if method == "nn-static":
        g = np.random.default_rng(0)
        hidden = [(0.3 * g.normal(size=(11, 8)), np.zeros(8))]
        last = (0.05 * g.normal(size=(8, 6)), np.zeros(6))
        net = MLPFeatureMap(hidden, last, lead_times=(2, 5))
        pred: Any = StaticNetworkPredictor(net).fit(TRAIN)
    elif method == "const-velocity":
        pred = ConstantVelocityPredictor(horizon=(2, 5), cov=1e-4 * np.eye(6))
    else:
        pred = KalmanPredictor("cv", horizon=(2, 5))
    back = load_predictor(pred.save(tmp_path / "g.npz"))
    assert back.leads == (2, 5)


@pytest.mark.parametrize(
    "name", ["nnrls.__main__:x", "nnrls.cli:main", "nnrls.evaluation.runner:evaluate"]
)
def test_a_file_naming_code_that_runs_when_imported_or_called_is_refused(
    tmp_path: Path, name: str
) -> None:
    """Importing nnrls.__main__ ran the command line; a function in an attribute
    (``_start = nnrls.cli:main``) was called by the predictor."""
    path = kalman_file(tmp_path)

    def change(state: Any) -> Any:
        state["dict"]["_start"] = {"$": "name", "v": name}
        return state

    rewrite(path, change)
    with pytest.raises(ValueError, match=r"not an allowed nnrls one|may not hold"):
        load_predictor(path)


def test_an_unfitted_predictor_is_not_saved(tmp_path: Path) -> None:
    """It saved, then loading called the file 'damaged or edited'."""
    from nnrls.predictors import StaticNetworkPredictor

    with pytest.raises(ValueError, match=r"cannot forecast yet .fit it first"):
        StaticNetworkPredictor(NET).save(tmp_path / "u.npz")
    assert not (tmp_path / "u.npz").exists()


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0, 0.0, "x", True])
def test_an_edited_fitted_step_size_is_refused(tmp_path: Path, value: Any) -> None:
    """OnlineGradient's step size is fitted from the data (not an option): a file edited
    to NaN, inf, -1 or 0 loaded and adapted nothing, or diverged."""
    from tests.predictor_zoo import ZOO

    path = Path(ZOO["sgd"][1]().save(tmp_path / "sgd.npz"))
    assert vars(load_predictor(path))["_step"] > 0  # the file as saved loads

    def change(state: Any) -> Any:
        state["dict"]["_step"] = value
        return state

    rewrite(path, change)
    with pytest.raises(ValueError, match=r"_step is .* \(an edited file\)|_step"):
        load_predictor(path)


@pytest.mark.parametrize("value", ["x", -1, 10**20, 2])
@pytest.mark.parametrize(("zoo", "where"), [("mixture", ("components", "v", 0)),
                                            ("conformal", ("base",))])  # fmt: skip
def test_an_edited_horizon_of_a_nested_predictor_is_refused(
    tmp_path: Path, zoo: str, where: tuple[Any, ...], value: Any
) -> None:
    """A part's horizon edited to "x", -1 or 1e20 loaded (the remake took its lead times,
    not its horizon) and failed later, or gave no rows; now its lead times and horizon
    must be what its options make."""
    from tests.predictor_zoo import ZOO

    path = Path(ZOO[zoo][1]().save(tmp_path / "m.npz"))

    def change(state: Any) -> Any:
        node = state["dict"]
        for key in where:
            node = node[key]
        node["dict"]["horizon"] = value
        return state

    rewrite(path, change)
    with pytest.raises(ValueError, match="horizon"):
        load_predictor(path)


def _array_key(tree: Any, name: str) -> str:
    """The array key of the first attribute `name` in a state tree."""
    for n in nodes(tree):
        v = n.get(name)
        if isinstance(v, dict) and v.get("$") == "array":
            return str(v["key"])
    raise KeyError(name)


@pytest.mark.parametrize(("name", "value"), [("_head", 10**5), ("_count", 9), ("_count", -1)])
def test_a_calibrator_whose_windows_do_not_fit_is_refused(
    tmp_path: Path, name: str, value: int
) -> None:
    """The compiled calibration round does not check bounds: the loader does."""
    from nnrls.predictors import ConformalPredictor, ConstantVelocityPredictor

    P = np.cumsum(np.random.default_rng(1).normal(0, 0.01, (300, 3)), axis=0)
    cp = ConformalPredictor(ConstantVelocityPredictor(horizon=2, cov=1e-6), window=8)
    cp.run_trial(P, label=1)
    path = cp.save(tmp_path / "m.npz")
    load_predictor(path)  # as saved: fine
    with zipfile.ZipFile(path) as z:
        state = json.loads(z.read("state.json"))
    rewrite(path, **{_array_key(state, name): np.full(2, value, dtype=np.int64)})
    with pytest.raises(ValueError, match=r"m\.npz: its calibrator's state is not valid"):
        load_predictor(path)
