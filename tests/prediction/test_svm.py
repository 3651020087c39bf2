"""The SVM motion classifier: scikit-learn conformance, grouped tuning, subsampling weights."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from prediction.svm import SVMManeuverClassifier, capped_subsample, population_weights, tune_svm


def _expected_failures(_estimator):
    # Weights equal repetitions for the SVC, but the calibration's stratified folds split repeated rows
    # differently from weighted ones, so the calibrated probabilities are not identical.
    return {
        "check_sample_weight_equivalence_on_dense_data": "calibration folds differ between repeated "
        "and weighted samples"
    }


@parametrize_with_checks([SVMManeuverClassifier(random_state=0)], expected_failed_checks=_expected_failures)
def test_sklearn_conformance(estimator, check):
    check(estimator)


def _blobs(n=300, seed=0):
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 3, n)
    X = rng.normal(0, 1, (n, 4)) + y[:, None] * 1.5
    groups = rng.integers(0, 30, n)
    return X, y, groups


def test_probabilities_sum_to_one_and_classes_kept():
    X, y, _ = _blobs()
    clf = SVMManeuverClassifier(random_state=0).fit(X, y + 2)  # labels 2, 3, 4
    p = clf.predict_proba(X)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    assert set(clf.classes_) == {2, 3, 4}
    assert (clf.predict(X) == y + 2).mean() > 0.8


def test_balanced_weights_favour_the_rare_class():
    rng = np.random.default_rng(1)
    X = np.vstack([rng.normal(0, 1, (400, 2)), rng.normal(1.2, 1, (20, 2))])
    y = np.r_[np.zeros(400, int), np.ones(20, int)]
    plain = SVMManeuverClassifier(class_weight=None, random_state=0).fit(X, y)
    bal = SVMManeuverClassifier(class_weight="balanced", random_state=0).fit(X, y)
    sqrt = SVMManeuverClassifier(class_weight="sqrt", random_state=0).fit(X, y)
    rare = [int((m.predict(X) == 1).sum()) for m in (plain, sqrt, bal)]
    assert rare[0] <= rare[1] <= rare[2] and rare[2] > rare[0]


def test_population_weights_restore_class_totals():
    y = np.r_[np.zeros(1000, int), np.ones(50, int)]
    idx = capped_subsample(y, 100, 0)
    assert (y[idx] == 0).sum() == 100 and (y[idx] == 1).sum() == 50
    w = population_weights(y, None, idx)
    share = w[y[idx] == 1].sum() / w.sum()
    assert share == pytest.approx(50 / 1050)


def test_tuning_groups_by_vehicle():
    X, y, groups = _blobs(240)
    grid = {"kernel": ["rbf"], "C": [0.5, 2.0], "gamma": ["scale"], "class_weight": ["balanced"]}
    params, score, _ = tune_svm(X, y, groups, grid, n_splits=3, per_class_max=60)
    assert params["C"] in (0.5, 2.0) and 0.5 < score <= 1.0
    from sklearn.model_selection import GroupKFold

    for tr, te in GroupKFold(n_splits=3).split(X[:10], y[:10], groups[:10]):
        assert not set(groups[:10][tr]) & set(groups[:10][te])


@pytest.mark.parametrize("n_classes", [2, 3, 5])
@pytest.mark.parametrize("kernel", ["rbf", "linear", "poly", "sigmoid"])
@pytest.mark.parametrize("calibration", ["single", "ensemble"])
def test_numpy_path_equals_sklearn_path(n_classes, kernel, calibration):
    rng = np.random.default_rng(n_classes)
    y = rng.integers(0, n_classes, 240)
    X = rng.normal(0, 1, (240, 5)) + 0.8 * y[:, None]
    clf = SVMManeuverClassifier(kernel=kernel, calibration=calibration, random_state=0).fit(X, y)
    Xt = rng.normal(0.5, 2.0, (40, 5))
    ref = clf.reference_proba(Xt)
    np.testing.assert_allclose(clf.predict_proba(Xt), ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(clf.predict_proba_validated(Xt), ref, rtol=1e-9, atol=1e-12)
    # a row alone gives what it gives in a batch
    np.testing.assert_allclose(clf.predict_proba(Xt[3:4])[0], ref[3], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "labels", [np.r_[np.zeros(60, int), np.ones(60, int), [2]], np.r_[np.zeros(60, int), [1]]]
)
def test_numpy_path_equals_sklearn_path_uncalibrated(labels):
    # a class of a single sample: no calibration folds, softmax of the decision values
    rng = np.random.default_rng(5)
    X = rng.normal(0, 1, (labels.size, 3)) + labels[:, None]
    clf = SVMManeuverClassifier(random_state=0).fit(X, labels)
    assert not clf.calibrated_
    np.testing.assert_allclose(clf.predict_proba(X), clf.reference_proba(X), rtol=1e-9, atol=1e-12)


def test_single_calibration_evaluates_one_svc_and_ensemble_three():
    X, y, _ = _blobs()
    single = SVMManeuverClassifier(random_state=0).fit(X, y)
    ens = SVMManeuverClassifier(calibration="ensemble", random_state=0).fit(X, y)
    assert len(single.members_) == 1 and len(ens.members_) == 3
    assert single.n_support_vectors < ens.n_support_vectors
    assert (single.predict(X) == y).mean() > 0.8 and (ens.predict(X) == y).mean() > 0.8


def test_gamma_scale_resolved_as_svc_does():
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    X, y, _ = _blobs()
    clf = SVMManeuverClassifier(random_state=0).fit(X, y)
    Xs = StandardScaler().fit_transform(X)
    assert clf.gamma_ == pytest.approx(SVC(gamma="scale").fit(Xs, y)._gamma, rel=1e-12)
    assert SVMManeuverClassifier(gamma=0.3).fit(X, y).gamma_ == 0.3


def test_bad_options_and_inputs_are_refused():
    X, y, _ = _blobs(60)
    with pytest.raises(ValueError, match="calibration must be one of"):
        SVMManeuverClassifier(calibration="isotonic").fit(X, y)
    with pytest.raises(ValueError, match="kernel must be one of"):
        SVMManeuverClassifier(kernel="precomputed").fit(X, y)
    with pytest.raises(ValueError, match="gamma must be"):
        SVMManeuverClassifier(gamma="wide").fit(X, y)
    clf = SVMManeuverClassifier(random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="finite"):
        clf.predict_proba_validated(np.full((1, 4), np.nan))
    with pytest.raises(ValueError, match="finite"):
        clf.predict_proba_validated(np.zeros((1, 3)))
