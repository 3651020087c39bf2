"""Fusion rules, model files (safe loading), the fused predictor and training from track sets."""

from __future__ import annotations

import io
import json
import pickle
import zipfile

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from support.data_synth import make_trackset

from prediction.fusion import (
    FusedPredictor,
    FusionModel,
    balanced_log_loss,
    fit_poe,
    poe,
    rollout_hypotheses,
    train_fusion_model,
)
from prediction.model_io import ModelFileError, read_model_file, write_model_file
from prediction.svm import SVMManeuverClassifier
from vehicle_models.maneuvers import MANEUVER_LABELS, Maneuver, OtherTracks, rollout
from vehicle_models.roles import Hypothesis, Predictor, ScenePrediction, TargetPrediction, Trajectory
from vehicle_models.scene import Road, Scene, VehicleState

prob_rows = arrays(np.float64, (4, 5), elements=st.floats(0.0, 1.0)).map(
    lambda a: (a + 1e-9) / (a + 1e-9).sum(axis=1, keepdims=True)
)


@given(p1=prob_rows, p2=prob_rows, alpha=st.floats(0, 3), beta=st.floats(0.1, 3))
def test_product_of_experts_sums_to_one(p1, p2, alpha, beta):
    out = poe(p1, p2, alpha, beta)
    np.testing.assert_allclose(out.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(out >= 0)


def test_poe_exponent_fitted_on_validation():
    rng = np.random.default_rng(0)
    y = rng.integers(0, 5, 600)
    noise = rng.dirichlet(np.ones(5), 600)
    informative = 0.5 * noise + 0.5 * np.eye(5)[y]  # level-k right half the time
    useless = rng.dirichlet(np.ones(5), 600)
    svm = 0.7 * rng.dirichlet(np.ones(5), 600) + 0.3 * np.eye(5)[y]
    a_good, _ = fit_poe(svm, informative, y)
    a_bad, _ = fit_poe(svm, useless, y)
    assert a_good > a_bad
    assert balanced_log_loss(poe(svm, informative, a_good), y) < balanced_log_loss(svm, y)


def _fitted_svm(seed=0):
    rng = np.random.default_rng(seed)
    y = np.arange(200) % 5
    X = rng.normal(0, 1, (200, 10)) + y[:, None]
    return SVMManeuverClassifier(random_state=0).fit(X, y)


class StubLevelK:
    """A level-k stand-in: fixed probabilities and one constant-speed 'keep' hypothesis per target."""

    def __init__(self, probs=(0.5, 0.1, 0.1, 0.2, 0.1)):
        self.probs = dict(zip(MANEUVER_LABELS, probs, strict=True))
        self.calls = 0

    def reset(self):
        self.calls = 0

    def predict(self, scene, targets=None):
        self.calls += 1
        targets = list(targets) if targets is not None else list(scene.ids)
        out = {}
        for vid in targets:
            me = scene.vehicle(vid)
            traj = Trajectory.constant_velocity(scene.time, me.x, me.y, me.v, me.lane, 5.0, 0.05)
            hyp = Hypothesis(vid, 0.5, traj, me.length, me.width, "keep", np.zeros(len(traj), bool))
            out[vid] = TargetPrediction(vid, self.probs, (hyp,))
        return ScenePrediction(scene.time, out)


@pytest.mark.slow
def test_fused_predictor_keeps_history_and_sums_to_one():
    model = FusionModel(svm=_fitted_svm(), method="poe", alpha=1.0, beta=1.0)
    lk = StubLevelK()
    fp = FusedPredictor(model, levelk=lk)
    assert isinstance(fp, Predictor)
    road = Road(3)
    out = None
    for k in range(40):  # 2 s at 20 Hz
        t = 0.05 * k
        ego = VehicleState(1, x=10.0 * t, y=road.lane_center(1), lane=1, v=10.0)
        cutter = VehicleState(2, x=30.0 + 12.0 * t, y=road.lane_center(0) + 0.5 * t, lane=0, v=12.0)
        out = fp.predict(Scene(t, road, (ego, cutter), ego_id=1), targets=[2])
        if k < 15:  # less than min_history_s of history: no motion evidence yet
            assert fp.features_of(2, Scene(t, road, (ego, cutter), ego_id=1)) is None
    assert fp.features_of(2, Scene(1.95, road, (ego, cutter), ego_id=1)) is not None
    tp = out.targets[2]
    assert sum(tp.maneuver_probabilities.values()) == pytest.approx(1.0)
    total = sum(h.probability for h in tp.hypotheses)
    assert 0 < total <= 1.0 + 1e-9
    assert {h.maneuver for h in tp.hypotheses} >= {"keep"}
    keep = next(h for h in tp.hypotheses if h.maneuver == "keep")
    assert keep.probability == pytest.approx(tp.maneuver_probabilities["keep"])
    fp.reset()
    assert fp.features_of(2, Scene(0.0, road, (ego, cutter), ego_id=1)) is None


def test_fused_predictor_without_levelk_rolls_out_maneuvers():
    fp = FusedPredictor(FusionModel(svm=_fitted_svm()))
    road = Road(3)
    scene = Scene(0.0, road, (VehicleState(1, 0.0, road.lane_center(1), 1, 20.0),), ego_id=None)
    tp = fp.predict(scene).targets[1]
    assert sum(tp.maneuver_probabilities.values()) == pytest.approx(1.0)
    assert len(tp.hypotheses) == 5  # uniform without history: every maneuver above 5 %
    assert sum(h.probability for h in tp.hypotheses) == pytest.approx(1.0)


def test_model_file_round_trip_and_metadata(tmp_path):
    model = FusionModel(svm=_fitted_svm(), method="poe", alpha=0.75, beta=1.25, info={"sources": ["x.csv"]})
    path = model.save(tmp_path / "m.model")
    back = FusionModel.load(path)
    X = np.random.default_rng(3).normal(0, 1, (7, 10))
    np.testing.assert_allclose(back.svm_proba(X), model.svm_proba(X))
    assert (back.method, back.alpha, back.beta) == ("poe", 0.75, 1.25)
    _, meta = read_model_file(path)
    assert meta["levelk_acc_version"] and len(meta["payload_sha256"]) == 64
    assert meta["sources"] == [{"path": "x.csv"}]


class Boom:
    """Pickling this runs code on load."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_code_execution_file_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.model"
    evil.write_bytes(pickle.dumps(Boom(str(marker))))
    with pytest.raises(ModelFileError, match="pickle/joblib files are refused"):
        FusionModel.load(evil)
    assert not marker.exists()


def test_untrusted_type_refused_by_name(tmp_path):
    import skops.io as sio
    from sklearn.tree import DecisionTreeClassifier

    good = tmp_path / "good.model"
    FusionModel(svm=_fitted_svm()).save(good)
    with zipfile.ZipFile(good) as zf:
        meta = json.loads(zf.read("metadata.json"))
    blob = sio.dumps({"svm": DecisionTreeClassifier().fit([[0], [1]], [0, 1]), "stacker": None})
    import hashlib

    meta["payload_sha256"] = hashlib.sha256(blob).hexdigest()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("metadata.json", json.dumps(meta))
        zf.writestr("payload.skops", blob)
    bad = tmp_path / "tree.model"
    bad.write_bytes(buf.getvalue())
    with pytest.raises(ModelFileError, match=r"untrusted type\(s\) sklearn\.tree\._tree\.Tree"):
        FusionModel.load(bad)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"levelk_acc_version": "9.0.0"}, "incompatible with this levelk-acc"),
        ({"format_version": 99}, "format version 99 is not supported"),
        ({"format_version": 1}, r"format 1: the SVM was an ensemble of 3 calibrated SVCs.*retrain"),
        ({"payload_sha256": "0" * 64}, "hash does not match"),
        ({"format": "other"}, "not levelk-acc-maneuver-model"),
    ],
)
def test_incompatible_or_altered_files_refused(tmp_path, change, match):
    path = write_model_file(tmp_path / "m.model", {"svm": _fitted_svm(), "stacker": None})
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read("metadata.json"))
        blob = zf.read("payload.skops")
    meta.update(change)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("metadata.json", json.dumps(meta))
        zf.writestr("payload.skops", blob)
    with pytest.raises(ModelFileError, match=match):
        read_model_file(path)


class TruthLevelK:
    """An informative stand-in for level-k on recorded tracks: reads the lateral speed of the scene."""

    def reset(self):
        pass

    def predict(self, scene, targets=None):
        out = {}
        for vid in targets:
            vy = scene.vehicle(vid).vy
            p = np.array([0.6, 0.1, 0.1, 0.1, 0.1])
            if vy > 0.1:
                p = np.array([0.1, 0.05, 0.05, 0.75, 0.05])
            elif vy < -0.1:
                p = np.array([0.1, 0.05, 0.05, 0.05, 0.75])
            out[vid] = TargetPrediction(vid, dict(zip(MANEUVER_LABELS, p, strict=True)), ())
        return ScenePrediction(scene.time, out)


@pytest.mark.slow
def test_train_from_track_sets(tmp_path):
    sets = [make_trackset(seed=s, n_vehicles=16, source=f"sim:{s}") for s in range(3)]
    grid = {"kernel": ["rbf"], "C": [1.0], "gamma": ["scale"], "class_weight": ["sqrt"]}
    model = train_fusion_model(
        sets, levelk_factory=TruthLevelK, grid=grid, per_class_max=150, tune_per_class_max=60
    )
    assert model.method in ("poe", "stack")
    assert set(model.info["validation_macro_f1"]) == {"svm", "levelk", "poe", "stack"}
    path = model.save(tmp_path / "sim.model")
    fp = FusedPredictor.from_file(path, levelk=TruthLevelK())
    scene = sets[0].scene_at(float(sets[0].times()[30]))
    pred = fp.predict(scene, targets=list(scene.ids))
    for tp in pred.targets.values():
        assert sum(tp.maneuver_probabilities.values()) == pytest.approx(1.0)
    alone = train_fusion_model(sets[:1], grid=grid, per_class_max=100, tune_per_class_max=50)
    assert alone.method == "svm" and "not available" in alone.info["levelk"]


def test_batched_rollout_hypotheses_equal_one_rollout_per_target():
    road = Road(3)
    vehicles = (
        VehicleState(0, 0.0, road.lane_center(1), 1, 22.0, length=16.5, width=2.55),
        VehicleState(1, 30.0, road.lane_center(1), 1, 18.0),
        VehicleState(2, 20.0, road.lane_center(0), 0, 25.0),
        VehicleState(3, 45.0, road.lane_center(2), 2, 20.0),
        VehicleState(4, 60.0, road.lane_center(0), 0, 19.0),
    )
    scene = Scene(3.0, road, vehicles, ego_id=0)
    wanted = {1: [Maneuver.LEFT, Maneuver.DECELERATE], 2: [Maneuver.LEFT], 3: [Maneuver.RIGHT, Maneuver.KEEP]}
    fused = {vid: np.full(5, 0.2) for vid in wanted}
    batched = rollout_hypotheses(scene, wanted, fused)
    t_rel = np.arange(101) * 0.05
    for vid, ms in wanted.items():
        me = scene.vehicle(vid)
        others = [v for v in vehicles if v.id != vid]
        tracks = OtherTracks(
            x=np.array([o.x + o.v * t_rel for o in others]),
            lane=np.array([np.full(101, o.lane) for o in others]),
            v=np.array([np.full(101, o.v) for o in others]),
            length=np.array([o.length for o in others]),
        )
        one = rollout(
            np.full(len(ms), me.x),
            np.full(len(ms), me.y),
            np.full(len(ms), me.v),
            np.array([[int(m)] for m in ms]),
            road,
            others=tracks,
            length=np.full(len(ms), me.length),
            dt=0.05,
            n_steps=100,
        )
        assert [h.maneuver for h in batched[vid]] == [m.label for m in ms]
        for c, h in enumerate(batched[vid]):
            np.testing.assert_array_equal(h.trajectory.x, one.x[c])
            np.testing.assert_array_equal(h.trajectory.y, one.y[c])
            np.testing.assert_array_equal(h.trajectory.v, one.v[c])
            np.testing.assert_array_equal(h.trajectory.t, 3.0 + one.t)
    # ego-lane occupancy relative to the truck's lane (1): vehicle 3 moving right enters it, keeping does not
    assert batched[3][0].in_ego_lane.any() and not batched[3][1].in_ego_lane.any()
    assert batched[1][1].in_ego_lane.all()


def test_levelk_scope_ego_game_asks_level_k_only_about_the_ego_game():
    from prediction.levelk import LevelKConfig

    class ScopedStub(StubLevelK):
        config = LevelKConfig()  # neighbourhood: 150 m ahead of the ego

        def predict(self, scene, targets=None):
            self.asked = list(targets)
            return super().predict(scene, targets)

    road = Road(3)
    ego = VehicleState(0, 0.0, road.lane_center(1), 1, 22.0, length=16.5, width=2.55)
    near = VehicleState(1, 60.0, road.lane_center(1), 1, 20.0)
    far = VehicleState(2, 180.0, road.lane_center(0), 0, 20.0)
    scene = Scene(0.0, road, (ego, near, far), ego_id=0)
    model = FusionModel(svm=_fitted_svm(), method="poe", alpha=1.0, beta=1.0)
    for scope, asked in (("all", [1, 2]), ("ego-game", [1])):
        lk = ScopedStub()
        out = FusedPredictor(model, levelk=lk, levelk_scope=scope).predict(scene, targets=[1, 2])
        assert lk.asked == asked and set(out.targets) == {1, 2}
        far_hyps = out.targets[2].hypotheses
        assert far_hyps and sum(h.probability for h in far_hyps) <= 1.0 + 1e-9
        if scope == "ego-game":  # no level-k hypothesis: maneuver-model rollouts (uniform: all five)
            assert {h.maneuver for h in far_hyps} == set(MANEUVER_LABELS)
    with pytest.raises(ValueError, match="levelk_scope"):
        FusedPredictor(model, levelk_scope="nearby")
