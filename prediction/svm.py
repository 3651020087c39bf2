"""The SVM motion predictor: p_svm(maneuver | the vehicle's own recent motion).

:class:`SVMManeuverClassifier` is a scikit-learn estimator (checked with ``parametrize_with_checks``):
standardisation, then an ``SVC`` whose one-vs-rest scores are turned into probabilities by a Platt
sigmoid per class (``CalibratedClassifierCV(method="sigmoid")``, stratified folds). Inputs are the
motion features of :mod:`prediction.data.features` — no neighbour information, which is the level-k
predictor's job.

Calibration (``calibration``):

* ``"single"`` (default, model format 2): **one** SVC fitted on all training rows; the sigmoids are
  fitted on its *out-of-fold* decision values (``calibration_cv`` stratified folds whose SVCs serve
  only to produce held-out scores: ``CalibratedClassifierCV(ensemble=False)``). Prediction evaluates
  one SVC.
* ``"ensemble"`` (what format 1 stored): ``calibration_cv`` SVCs, each fitted on the other folds and
  calibrated on its own fold, probabilities averaged; prediction evaluates every SVC.

docs/performance.md compares the two (and capped training sets, and a Nystroem kernel approximation)
on the held-out splits of docs/prediction_eval.md, accuracy and latency side by side.

Prediction. The closed loop calls ``predict_proba`` for a handful of vehicles 20 times a second;
scikit-learn's generic path (input checks, label encoders, one decision function and one sigmoid
object per class and per calibrated SVC) cost about 10 ms per call there, nearly all of it overhead.
``fit`` therefore also keeps the fitted model as plain arrays (``members_``: each SVC's support vectors
in the standardised space, its one-vs-one coefficients laid out per pair, its intercepts and its
sigmoids ``a``, ``b``), and ``predict_proba`` evaluates the same functions with NumPy — the kernel,
libsvm's one-vs-one decision values, scikit-learn's one-vs-rest vote/confidence transform, the
sigmoids and their normalisation — in a few matrix products. :meth:`reference_proba` runs
scikit-learn's own path on the same fitted objects; the tests hold the two equal to rounding.

Class imbalance. Lane changes are 2–4 % of samples. The class weights (``class_weight="balanced"`` by
default: inverse class frequency) apply twice: to the SVC's hinge loss, and to the calibrated
probabilities as a prior correction (``p_c ∝ w_c·p_c``; for "balanced" this is the posterior under
equal class priors). The argmax then maximises balanced accuracy rather than plain accuracy, which is
what the evaluation protocol reports next to accuracy; ``class_weight=None`` gives the plain calibrated
posterior. The fusion stage re-weights as it needs.

:func:`tune_svm` picks kernel, ``C`` and ``gamma`` by cross-validation grouped by vehicle
(``GroupKFold``: no vehicle in both a training and a validation fold), scored by the mean of balanced
accuracy and macro-F1 (:func:`balanced_score`), on a class-capped subsample (SVC training is quadratic
in the number of samples).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.special import expit
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.calibration import CalibratedClassifierCV
from sklearn.model_selection import GridSearchCV, GroupKFold, StratifiedKFold
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.utils import check_array
from sklearn.utils.class_weight import compute_class_weight
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

__all__ = [
    "CALIBRATIONS",
    "DEFAULT_GRID",
    "KERNELS",
    "SVMManeuverClassifier",
    "balanced_score",
    "capped_subsample",
    "class_weights",
    "population_weights",
    "resolve_gamma",
    "tune_svm",
]

DEFAULT_GRID: list[dict[str, list]] = [
    {
        "kernel": ["rbf"],
        "C": [0.3, 1.0, 3.0, 10.0],
        "gamma": ["scale", 0.3],
        "class_weight": ["balanced", "sqrt"],
    },
    {"kernel": ["linear"], "C": [1.0], "class_weight": ["balanced", "sqrt"]},
]


def balanced_score(estimator, X, y, sample_weight=None) -> float:
    """Tuning score: the mean of balanced accuracy and macro-F1 (the two figures the evaluation
    reports next to accuracy; either alone rewards over- or under-predicting the rare lane changes)."""
    import warnings

    from sklearn.metrics import balanced_accuracy_score, f1_score

    pred = estimator.predict(X)
    sw = sample_weight
    with warnings.catch_warnings():  # a small fold may lack a class the model predicts: scored as is
        warnings.filterwarnings("ignore", message="y_pred contains classes not in y_true")
        ba = balanced_accuracy_score(y, pred, sample_weight=sw)
    return 0.5 * (ba + f1_score(y, pred, average="macro", zero_division=0, sample_weight=sw))


CALIBRATIONS: tuple[str, ...] = ("single", "ensemble")
KERNELS: tuple[str, ...] = ("rbf", "linear", "poly", "sigmoid")
# SVC's own defaults for the polynomial and sigmoid kernels (the classifier does not expose them)
SVC_DEGREE = 3
SVC_COEF0 = 0.0


def resolve_gamma(gamma: str | float, X_scaled: np.ndarray) -> float:
    """The kernel coefficient SVC would use: ``"scale"`` = 1 / (n_features · Var(X)), ``"auto"`` =
    1 / n_features (on the standardised inputs), or the number given."""
    if isinstance(gamma, str):
        if gamma == "scale":
            var = float(X_scaled.var())
            return 1.0 / (X_scaled.shape[1] * var) if var != 0 else 1.0
        if gamma == "auto":
            return 1.0 / X_scaled.shape[1]
        raise ValueError(f"SVMManeuverClassifier: gamma must be 'scale', 'auto' or a number, got {gamma!r}")
    return float(gamma)


def _member(svc: SVC, calibrators: Sequence | None, gamma: float) -> dict[str, np.ndarray]:
    """One fitted SVC (and its per-class sigmoids) as plain arrays.

    ``coef`` ``(n_pairs, n_SV)`` holds, for the one-vs-one classifier of classes ``(i, j)`` (pairs in
    libsvm's order (0,1), (0,2), …), the dual coefficients of the support vectors of ``i`` and ``j``
    (zero elsewhere), so that the pair's decision value is ``K(x, SV) @ coef[p] + intercept[p]`` — the
    layout of ``SVC.dual_coef_`` unpacked. With two classes it is SVC's (sign-flipped) binary form.
    """
    sv = np.ascontiguousarray(svc.support_vectors_, dtype=float)
    dual = np.asarray(svc.dual_coef_, dtype=float)
    classes = np.asarray(svc.classes_, dtype=np.int64)
    k = classes.size
    starts = np.concatenate([[0], np.cumsum(svc.n_support_)])
    if k == 2:
        coef = dual.copy()
    else:
        coef = np.zeros((k * (k - 1) // 2, sv.shape[0]))
        p = 0
        for i in range(k):
            for j in range(i + 1, k):
                si, sj = slice(starts[i], starts[i + 1]), slice(starts[j], starts[j + 1])
                coef[p, si] = dual[j - 1, si]
                coef[p, sj] = dual[i, sj]
                p += 1
    member = {
        "sv": sv,
        "sv_sq": np.einsum("ij,ij->i", sv, sv),
        "coef_t": np.ascontiguousarray(coef.T),
        "intercept": np.asarray(svc.intercept_, dtype=float).copy(),
        "classes": classes,
        "gamma": np.array(float(gamma)),  # the kernel coefficient this SVC was fitted with
    }
    if k > 2:
        member["ovr_first"], member["ovr_second"], member["ovr_sign"] = _ovr_matrices(k)
    if calibrators is not None:
        member["a"] = np.array([float(c.a_) for c in calibrators])
        member["b"] = np.array([float(c.b_) for c in calibrators])
    return member


def _ovr_matrices(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(first, second, sign)``, each ``(k(k−1)/2, k)``: which class is ``i`` and which ``j`` in each
    one-vs-one pair (libsvm's order), and ``+1`` / ``−1`` at ``i`` / ``j``."""
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    first = np.zeros((len(pairs), k))
    second = np.zeros((len(pairs), k))
    for p, (i, j) in enumerate(pairs):
        first[p, i] = 1.0
        second[p, j] = 1.0
    return first, second, first - second


def _ovr_scores(dec: np.ndarray, m: Mapping[str, np.ndarray]) -> np.ndarray:
    """scikit-learn's one-vs-rest scores from one-vs-one decision values ``(N, k(k−1)/2)``: votes
    (pair ``(i, j)`` votes ``i`` when its value is ≥ 0, else ``j``) plus the summed confidences
    squashed into (−1/3, 1/3) — ``sklearn.utils.multiclass._ovr_decision_function(dec < 0, −dec, k)``
    as matrix products."""
    win_j = dec < 0
    votes = (~win_j) @ m["ovr_first"] + win_j @ m["ovr_second"]
    conf = dec @ m["ovr_sign"]
    return votes + conf / (3.0 * (np.abs(conf) + 1.0))


def class_weights(
    class_weight: str | Mapping | None,
    classes: np.ndarray,
    y_enc: np.ndarray,
    y: np.ndarray,
    sample_weight: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(prior, weights)`` per class (order of ``classes``; ``y_enc`` the class index of each row):
    the (weighted) class shares and the weights of the module docstring ("balanced", "sqrt", None,
    or a dict as scikit-learn reads it)."""
    n = classes.size
    wcounts = np.bincount(y_enc, weights=sample_weight, minlength=n).astype(float)
    prior = wcounts / wcounts.sum()
    balanced = wcounts.sum() / (n * np.maximum(wcounts, 1e-12))
    if class_weight is None:
        return prior, np.ones(n)
    if isinstance(class_weight, str) and class_weight == "balanced":
        return prior, balanced
    if isinstance(class_weight, str) and class_weight == "sqrt":
        return prior, np.sqrt(balanced)
    return prior, compute_class_weight(class_weight, classes=classes, y=y)


def _sample_weights(sample_weight, n_samples: int) -> np.ndarray:
    """``sample_weight`` as an ``(n_samples,)`` array (a number: the same weight for all), checked
    as scikit-learn's estimators check it (1-D, one per sample, not all zero)."""
    if isinstance(sample_weight, numbers.Number):
        sw = np.full(n_samples, sample_weight)
    else:
        sw = check_array(
            sample_weight,
            accept_sparse=False,
            ensure_2d=False,
            dtype=[np.float64, np.float32],
            order="C",
            input_name="sample_weight",
        )
        if sw.ndim != 1:
            raise ValueError(f"sample_weight must be a number or a 1-D array of {n_samples}, got {sw.ndim}-D")
        if sw.shape != (n_samples,):
            raise ValueError(f"sample_weight.shape == {sw.shape}, expected {(n_samples,)}")
    if np.all(sw == 0):
        raise ValueError("Sample weights must contain at least one non-zero number.")
    return sw


class SVMManeuverClassifier(ClassifierMixin, BaseEstimator):
    """Standardise → SVC → calibrated probabilities.

    Parameters
    ----------
    kernel, C, gamma
        Passed to :class:`sklearn.svm.SVC` (kernel one of :data:`KERNELS`; ``gamma`` ``"scale"`` and
        ``"auto"`` are resolved on the standardised training inputs exactly as SVC does, and stored as
        ``gamma_``).
    class_weight
        Class weights of the SVC loss and of the probability prior correction: ``"balanced"``
        (default, see the module docstring), ``"sqrt"`` (square root of the balanced weights: half-way
        between the plain posterior and the equal-prior one), ``None`` or a dict.
    calibration
        ``"single"`` (default: one SVC, sigmoids fitted on out-of-fold decision values) or
        ``"ensemble"`` (one calibrated SVC per fold, averaged); see the module docstring.
    calibration_cv
        Folds of the sigmoid calibration (reduced to the smallest class count when needed; with a
        class of a single sample, a softmax of the one-vs-rest decision values is used instead).
    random_state
        Seed of the calibration folds.
    """

    def __init__(
        self,
        kernel: str = "rbf",
        C: float = 1.0,
        gamma: str | float = "scale",
        class_weight: str | Mapping | None = "balanced",
        calibration: str = "single",
        calibration_cv: int = 3,
        random_state: int | None = None,
    ) -> None:
        self.kernel = kernel
        self.C = C
        self.gamma = gamma
        self.class_weight = class_weight
        self.calibration = calibration
        self.calibration_cv = calibration_cv
        self.random_state = random_state

    def _svc(self) -> SVC:
        weights = {i: float(w) for i, w in enumerate(self.class_weight_)}
        return SVC(kernel=self.kernel, C=self.C, gamma=self.gamma_, class_weight=weights)

    def fit(self, X, y, sample_weight=None):
        """Fit on ``X`` ``(N, F)``, labels ``y``; ``sample_weight`` (optional, ``(N,)``) makes a
        subsample stand for its population: priors and class weights use the weighted counts."""
        if self.kernel not in KERNELS:
            raise ValueError(f"SVMManeuverClassifier: kernel must be one of {KERNELS}, got {self.kernel!r}")
        if self.calibration not in CALIBRATIONS:
            raise ValueError(
                f"SVMManeuverClassifier: calibration must be one of {CALIBRATIONS}, got {self.calibration!r}"
            )
        X, y = validate_data(self, X, y)
        check_classification_targets(y)
        sw = None
        if sample_weight is not None:
            sw = _sample_weights(sample_weight, X.shape[0])
            keep = sw > 0  # a zero weight is the same as leaving the sample out
            X, y, sw = X[keep], y[keep], sw[keep]
            if y.size == 0:
                raise ValueError("SVMManeuverClassifier.fit: every sample weight is zero")
        self.classes_, y_enc = np.unique(y, return_inverse=True)
        counts = np.bincount(y_enc, minlength=self.classes_.size).astype(float)
        self.prior_, self.class_weight_ = class_weights(self.class_weight, self.classes_, y_enc, y, sw)
        self.members_: list[dict[str, np.ndarray]] = []
        if self.classes_.size == 1:
            self.model_ = None
            self.calibrated_ = False
            self.gamma_ = 1.0
            return self
        scaler = StandardScaler().fit(X)
        self.gamma_ = resolve_gamma(self.gamma, scaler.transform(X))
        folds = int(min(self.calibration_cv, counts.min()))
        if folds >= 2:
            cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=self.random_state)
            clf = CalibratedClassifierCV(
                self._svc(), method="sigmoid", cv=cv, ensemble=self.calibration == "ensemble"
            )
            self.calibrated_ = True
        else:
            clf = self._svc()
            self.calibrated_ = False
        fit_params = {} if sw is None else {"clf__sample_weight": sw}
        self.model_ = Pipeline([("scale", StandardScaler()), ("clf", clf)]).fit(X, y_enc, **fit_params)
        fitted_scaler = self.model_.named_steps["scale"]
        self.scale_mean_ = np.asarray(fitted_scaler.mean_, dtype=float).copy()
        self.scale_std_ = np.asarray(fitted_scaler.scale_, dtype=float).copy()
        if self.calibrated_:
            pairs = [(cc.estimator, cc.calibrators) for cc in clf.calibrated_classifiers_]
        else:
            pairs = [(clf, None)]
        self.members_ = [_member(svc, cal, self.gamma_) for svc, cal in pairs]
        return self

    # --- prediction ------------------------------------------------------------------------------
    def _kernel(self, Xs: np.ndarray, m: Mapping[str, np.ndarray]) -> np.ndarray:
        dot = Xs @ m["sv"].T
        if self.kernel == "linear":
            return dot
        gamma = float(m["gamma"])
        if self.kernel == "rbf":
            d2 = np.einsum("ij,ij->i", Xs, Xs)[:, None] + m["sv_sq"][None, :] - 2.0 * dot
            return np.exp(-gamma * np.maximum(d2, 0.0))
        if self.kernel == "poly":
            return (gamma * dot + SVC_COEF0) ** SVC_DEGREE
        return np.tanh(gamma * dot + SVC_COEF0)

    def _member_proba(self, Xs: np.ndarray, m: Mapping[str, np.ndarray]) -> np.ndarray:
        """``(N, n_classes)`` of one member: calibrated probabilities, or (uncalibrated) the
        exponentiated one-vs-rest scores (normalised later)."""
        n_cls = self.classes_.size
        dec = self._kernel(Xs, m) @ m["coef_t"] + m["intercept"]
        k = m["classes"].size
        scores = _ovr_scores(dec, m) if k > 2 else dec  # (N, k) or, binary, (N, 1)
        out = np.zeros((Xs.shape[0], n_cls))
        if "a" not in m:
            s = np.column_stack([-scores[:, 0], scores[:, 0]]) if k == 2 else scores
            s = s - s.max(axis=1, keepdims=True)
            out[:, m["classes"]] = np.exp(s)
            return out
        if n_cls == 2:  # one sigmoid, for the second class (scikit-learn's binary calibration)
            out[:, 1] = expit(-(m["a"][0] * scores[:, 0] + m["b"][0]))
            out[:, 0] = 1.0 - out[:, 1]
            return out
        out[:, m["classes"]] = expit(-(m["a"] * scores + m["b"]))
        total = out.sum(axis=1, keepdims=True)
        return np.divide(out, total, out=np.full_like(out, 1.0 / n_cls), where=total != 0)

    def _finish(self, p: np.ndarray) -> np.ndarray:
        n_cls = self.classes_.size
        p = np.asarray(p, dtype=float).reshape(-1, n_cls)
        p = p * self.class_weight_  # prior correction (see the module docstring)
        p = np.clip(p, 0.0, None)
        total = p.sum(axis=1, keepdims=True)
        bad = total[:, 0] <= 0
        p[bad] = 1.0 / n_cls
        total[bad] = 1.0
        return p / total

    def predict_proba(self, X) -> np.ndarray:
        """``(N, n_classes)`` probabilities in the order of ``classes_``; rows sum to 1."""
        check_is_fitted(self, "classes_")
        return self._proba(validate_data(self, X, reset=False))

    def predict_proba_validated(self, X: np.ndarray) -> np.ndarray:
        """:meth:`predict_proba` for inputs already known to be a finite float ``(N, n_features_in_)``
        array: scikit-learn's input validation (about 0.2 ms a call) is reduced to a shape and
        finiteness check. The closed loop's call, 20 times a second."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_ or not np.all(np.isfinite(X)):
            raise ValueError(
                f"SVMManeuverClassifier: expected a finite (N, {self.n_features_in_}) array, got "
                f"shape {X.shape}"
            )
        return self._proba(X)

    def _proba(self, X: np.ndarray) -> np.ndarray:
        if self.model_ is None:
            return np.ones((X.shape[0], 1))
        Xs = (np.asarray(X, dtype=float) - self.scale_mean_) / self.scale_std_
        p = self._member_proba(Xs, self.members_[0])
        for m in self.members_[1:]:
            p += self._member_proba(Xs, m)
        if len(self.members_) > 1:
            p /= len(self.members_)
        return self._finish(p)

    def reference_proba(self, X) -> np.ndarray:
        """``predict_proba`` through scikit-learn's own objects (the slow reference: tests, benches)."""
        check_is_fitted(self, "classes_")
        X = validate_data(self, X, reset=False)
        if self.model_ is None:
            return np.ones((X.shape[0], 1))
        if self.calibrated_:
            p = self.model_.predict_proba(X)
        else:
            scores = self.model_.decision_function(X)
            scores = np.column_stack([-scores, scores]) if scores.ndim == 1 else scores
            p = np.exp(scores - scores.max(axis=1, keepdims=True))
        return self._finish(p)

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self, "classes_")
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]

    @property
    def n_support_vectors(self) -> int:
        """Support vectors evaluated per prediction (all members)."""
        return int(sum(m["sv"].shape[0] for m in getattr(self, "members_", [])))


def capped_subsample(
    y: np.ndarray, per_class_max: int, rng: np.random.Generator | int | None = 0
) -> np.ndarray:
    """Indices of at most ``per_class_max`` random samples of each class (all of a smaller class)."""
    rng = np.random.default_rng(rng)
    keep = []
    for c in np.unique(y):
        idx = np.flatnonzero(y == c)
        if idx.size > per_class_max:
            idx = rng.choice(idx, per_class_max, replace=False)
        keep.append(idx)
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, dtype=int)


def population_weights(y: np.ndarray, weight: np.ndarray | None, idx: np.ndarray) -> np.ndarray:
    """Weights for the rows ``idx`` of a class-capped subsample so that each class weighs, in total,
    what it weighs in the whole sample (``weight``: the whole sample's row weights, default 1)."""
    y = np.asarray(y)
    w = np.ones(y.size) if weight is None else np.asarray(weight, dtype=float)
    out = w[idx].copy()
    for c in np.unique(y[idx]):
        rows = y[idx] == c
        out[rows] *= w[y == c].sum() / max(w[idx][rows].sum(), 1e-12)
    return out / out.mean()


def tune_svm(
    X: np.ndarray,
    y: np.ndarray,
    groups: Sequence,
    grid: list[dict[str, list]] | dict[str, list] | None = None,
    *,
    n_splits: int = 3,
    per_class_max: int = 800,
    scoring=balanced_score,
    random_state: int = 0,
    weight: np.ndarray | None = None,
) -> tuple[dict, float, GridSearchCV]:
    """Grid search over kernel/C/gamma with folds grouped by vehicle.

    Returns ``(best_params, best_score, search)``; the search runs on a subsample of at most
    ``per_class_max`` samples per class.
    """
    groups = np.asarray(groups)
    idx = capped_subsample(np.asarray(y), per_class_max, random_state)
    n_groups = np.unique(groups[idx]).size
    splits = max(2, min(n_splits, n_groups))
    search = GridSearchCV(
        SVMManeuverClassifier(random_state=random_state),
        grid or DEFAULT_GRID,
        scoring=scoring,
        cv=GroupKFold(n_splits=splits),
        n_jobs=1,
        refit=False,
        error_score="raise",
    )
    sw = population_weights(y, weight, idx)
    search.fit(np.asarray(X)[idx], np.asarray(y)[idx], groups=groups[idx], sample_weight=sw)
    return dict(search.best_params_), float(search.best_score_), search
