"""Accuracy and latency of SVM variants side by side, on the held-out splits of docs/prediction_eval.md.

``python -m prediction.svm_bench [--horizons 3] [--data-dir ../shared/data] [--out FILE.json]``

For each road (I-80 by vehicle and time, US-101 by map number: the splits of docs/prediction_eval.md)
and horizon, the SVM's hyper-parameters are tuned once (:func:`prediction.svm.tune_svm`, as
``levelk-acc train`` does) and every variant is fitted with them on the same class-capped training
subsample rule, then scored on the test split with the SVM alone (accuracy, balanced accuracy,
macro-F1: :func:`prediction.evaluate.prediction_metrics`). Latency: ``predict_proba`` of 6 rows (the
closed loop's targets per cycle) and of 1 row, p50/p99 over many calls, single-threaded.

Variants:

* ``ensemble``: 3 calibrated SVCs averaged (model format 1), NumPy path and scikit-learn's path;
* ``single``: one SVC + sigmoids on out-of-fold decision values (format 2, the default), both paths;
* ``single, cap N``: the same fitted on at most N rows per class (fewer support vectors);
* ``nystroem M + linear SVM``: an RBF Nystroem map of M landmarks, a ``LinearSVC`` and the same
  sigmoid calibration (a kernel approximation: the cost no longer grows with the support vectors).

Each variant's difference to the ensemble (format 1) is also given with a 95 % interval from a paired
bootstrap over the test vehicles (``BOOTSTRAP`` resamples of whole vehicles): the test sets hold few
lane changes, so a point or two of balanced accuracy can be one vehicle.

Prints (and writes with ``--out``) a JSON table. Needs ``../shared/data``; takes several minutes.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from prediction.data.dataset import build_samples
from prediction.data.features import FeatureConfig
from prediction.data.labels import LabelConfig
from prediction.evaluate import load_data, prediction_metrics
from prediction.fusion import expand_proba, normalise_probabilities
from prediction.svm import (
    SVMManeuverClassifier,
    capped_subsample,
    class_weights,
    population_weights,
    resolve_gamma,
    tune_svm,
)

__all__ = ["NystroemSVM", "compare", "main"]

BOOTSTRAP = 400  # paired resamples of the test vehicles
PER_CLASS_MAX = 1500  # rows per class the product's SVM is fitted on (train_fusion_model's default)
TUNE_PER_CLASS_MAX = 600


class NystroemSVM:
    """Standardise → RBF Nystroem features → linear SVM → per-class sigmoids (out-of-fold), with
    the same class weighting and prior correction as :class:`~prediction.svm.SVMManeuverClassifier`."""

    def __init__(self, n_components: int, C: float, gamma: str | float, class_weight, random_state: int = 0):
        self.n_components = n_components
        self.C = C
        self.gamma = gamma
        self.class_weight = class_weight
        self.random_state = random_state

    def fit(self, X, y, sample_weight=None):
        from sklearn.calibration import CalibratedClassifierCV
        from sklearn.kernel_approximation import Nystroem
        from sklearn.model_selection import StratifiedKFold
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import LinearSVC

        self.classes_, y_enc = np.unique(y, return_inverse=True)
        _, self.class_weight_ = class_weights(self.class_weight, self.classes_, y_enc, y, sample_weight)
        self.scaler_ = StandardScaler().fit(X)
        Xs = self.scaler_.transform(X)
        self.gamma_ = resolve_gamma(self.gamma, Xs)
        self.map_ = Nystroem(
            gamma=self.gamma_,
            n_components=min(self.n_components, Xs.shape[0]),
            random_state=self.random_state,
        ).fit(Xs)
        Z = self.map_.transform(Xs)
        weights = {i: float(w) for i, w in enumerate(self.class_weight_)}
        svc = LinearSVC(C=self.C, class_weight=weights, max_iter=5000, random_state=self.random_state)
        cv = StratifiedKFold(n_splits=3, shuffle=True, random_state=self.random_state)
        self.clf_ = CalibratedClassifierCV(svc, method="sigmoid", cv=cv, ensemble=False)
        self.clf_.fit(Z, y_enc, sample_weight=sample_weight)
        cc = self.clf_.calibrated_classifiers_[0]
        self.w_ = np.asarray(cc.estimator.coef_, dtype=float)  # (k, M) one-vs-rest
        self.b_ = np.asarray(cc.estimator.intercept_, dtype=float)
        self.sa_ = np.array([c.a_ for c in cc.calibrators])
        self.sb_ = np.array([c.b_ for c in cc.calibrators])
        self.landmarks_ = self.map_.components_
        self.lm_sq_ = np.einsum("ij,ij->i", self.landmarks_, self.landmarks_)
        self.norm_t_ = np.ascontiguousarray(self.map_.normalization_.T)
        return self

    def predict_proba(self, X) -> np.ndarray:
        """NumPy path: kernel to the landmarks, the Nystroem map, the linear scores, the sigmoids."""
        from scipy.special import expit

        Xs = (np.asarray(X, float) - self.scaler_.mean_) / self.scaler_.scale_
        d2 = np.einsum("ij,ij->i", Xs, Xs)[:, None] + self.lm_sq_[None, :] - 2.0 * Xs @ self.landmarks_.T
        Z = np.exp(-self.gamma_ * np.maximum(d2, 0.0)) @ self.norm_t_
        scores = Z @ self.w_.T + self.b_
        p = expit(-(self.sa_ * scores + self.sb_))
        p = p / np.maximum(p.sum(axis=1, keepdims=True), 1e-300)
        p = p * self.class_weight_
        return p / p.sum(axis=1, keepdims=True)

    def reference_proba(self, X) -> np.ndarray:
        Z = self.map_.transform(self.scaler_.transform(np.asarray(X, float)))
        p = self.clf_.predict_proba(Z) * self.class_weight_
        return p / p.sum(axis=1, keepdims=True)

    @property
    def n_support_vectors(self) -> int:
        return int(self.landmarks_.shape[0])


def _latency(fn, X: np.ndarray, calls: int) -> dict[str, float]:
    for _ in range(10):
        fn(X)
    ts = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        fn(X)
        ts[i] = time.perf_counter() - t0
    ms = ts * 1e3
    return {
        "p50_ms": round(float(np.percentile(ms, 50)), 4),
        "p99_ms": round(float(np.percentile(ms, 99)), 4),
    }


def _scores(y: np.ndarray, pred: np.ndarray) -> tuple[float, float]:
    """(balanced accuracy, macro-F1 over the classes present), as prediction_metrics defines them."""
    import warnings

    from sklearn.metrics import balanced_accuracy_score, f1_score

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="y_pred contains classes not in y_true")
        ba = float(balanced_accuracy_score(y, pred))
    return ba, float(f1_score(y, pred, labels=np.unique(y), average="macro", zero_division=0))


def _paired_bootstrap(y, pred, ref, groups, n: int, seed: int) -> dict[str, list[float]]:
    """95 % intervals (points) of the differences ``pred − ref`` in balanced accuracy and macro-F1,
    resampling whole test vehicles."""
    rng = np.random.default_rng(seed)
    keys, inverse = np.unique(groups, return_inverse=True)
    rows = [np.flatnonzero(inverse == k) for k in range(keys.size)]
    d_ba, d_f1 = [], []
    for _ in range(n):
        idx = np.concatenate([rows[k] for k in rng.integers(0, keys.size, keys.size)])
        a, b = _scores(y[idx], pred[idx]), _scores(y[idx], ref[idx])
        d_ba.append(100 * (a[0] - b[0]))
        d_f1.append(100 * (a[1] - b[1]))
    return {
        "balanced_accuracy_diff_ci95": [round(float(v), 1) for v in np.percentile(d_ba, [2.5, 97.5])],
        "macro_f1_diff_ci95": [round(float(v), 1) for v in np.percentile(d_f1, [2.5, 97.5])],
    }


def _splits(data_dir: Path) -> dict[str, dict[str, Any]]:
    us = data_dir / "commonroad_us101"
    train_maps = [
        p for p in sorted(us.glob("USA_US101-*_*.xml")) if int(p.name.split("-")[1].split("_")[0]) < 10
    ]
    test_maps = [p for p in sorted(us.glob("USA_US101-1[0-5]_*.xml"))] + [
        data_dir / "commonroad" / "USA_US101-3_3_T-1.xml",
        data_dir / "commonroad" / "USA_US101-4_1_T-1.xml",
    ]
    i80 = data_dir / "ngsim_i80_coifman" / "trajectories.csv"
    return {
        "I-80 (test: vehicles in minutes 7-10)": {
            "train": ([i80], (0.0, 420.0)),
            "test": ([i80], (420.0, 600.0)),
        },
        "US-101 (test: maps 3, 4, 10-15)": {"train": (train_maps, None), "test": (test_maps, None)},
    }


def compare(data_dir: Path, horizons: tuple[float, ...] = (3.0,), calls: int = 400, seed: int = 0) -> dict:
    """The table of the module docstring, as a dict."""
    fcfg = FeatureConfig()
    rows = []
    for road, split in _splits(data_dir).items():
        train_sets = load_data(split["train"][0])
        test_sets = load_data(split["test"][0])
        for h in horizons:
            lcfg = LabelConfig(horizon_s=h)
            tr = build_samples(train_sets, fcfg, lcfg, time_range=split["train"][1], dense_lane_changes=True)
            te = build_samples(test_sets, fcfg, lcfg, time_range=split["test"][1])
            X, y, w, groups = tr.X, tr.y, tr.weight, tr.groups
            t0 = time.perf_counter()
            params, cv_score, _ = tune_svm(
                X, y, groups, n_splits=3, per_class_max=TUNE_PER_CLASS_MAX, random_state=seed, weight=w
            )
            tune_s = time.perf_counter() - t0
            variants: list[tuple[str, Any, int]] = [
                (
                    "ensemble (format 1)",
                    SVMManeuverClassifier(random_state=seed, calibration="ensemble", **params),
                    PER_CLASS_MAX,
                ),
                (
                    "single (format 2, default)",
                    SVMManeuverClassifier(random_state=seed, **params),
                    PER_CLASS_MAX,
                ),
                ("single, cap 600", SVMManeuverClassifier(random_state=seed, **params), 600),
                ("single, cap 300", SVMManeuverClassifier(random_state=seed, **params), 300),
            ]
            if params.get("kernel") == "rbf":
                for m_comp in (100, 300):
                    est = NystroemSVM(
                        m_comp, params["C"], params.get("gamma", "scale"), params["class_weight"], seed
                    )
                    variants.append((f"nystroem {m_comp} + linear SVM", est, PER_CLASS_MAX))
            X6, X1 = te.X[:6], te.X[:1]
            ref_pred = None  # the first variant's predictions: the reference of the bootstrap
            for name, est, cap in variants:
                sub = capped_subsample(y, cap, seed)
                sw = population_weights(y, w, sub)
                t0 = time.perf_counter()
                est.fit(X[sub], y[sub], sample_weight=sw)
                fit_s = time.perf_counter() - t0
                fast = getattr(est, "predict_proba_validated", est.predict_proba)
                proba = normalise_probabilities(expand_proba(fast(te.X), est.classes_))
                ref = est.reference_proba(te.X)
                m = prediction_metrics(proba, te)
                pred = np.argmax(proba, axis=1)
                if ref_pred is None:
                    ref_pred = pred
                boot = _paired_bootstrap(te.y, pred, ref_pred, te.groups, BOOTSTRAP, seed)
                rows.append(
                    {
                        "road": road,
                        "horizon_s": h,
                        "variant": name,
                        "svm_params": params,
                        "fit_rows": int(sub.size),
                        "support_vectors": est.n_support_vectors,
                        "fit_s": round(fit_s, 2),
                        "test_samples": len(te),
                        "accuracy": round(100 * m["accuracy"], 1),
                        "balanced_accuracy": round(100 * m["balanced_accuracy"], 1),
                        "macro_f1": round(100 * m["macro_f1"], 1),
                        "vs_ensemble": boot,
                        "numpy_vs_sklearn_max_abs_diff": float(np.max(np.abs(fast(te.X) - ref))),
                        "latency_6_rows": _latency(fast, X6, calls),
                        "latency_1_row": _latency(fast, X1, calls),
                        "latency_6_rows_sklearn_path": _latency(
                            est.reference_proba, X6, max(40, calls // 10)
                        ),
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
            rows.append({"road": road, "horizon_s": h, "tune_s": round(tune_s, 1), "cv_score": cv_score})
    return {
        "what": "SVM alone on the held-out splits of docs/prediction_eval.md; latency single-threaded",
        "machine": platform.machine(),
        "python": platform.python_version(),
        "rows": rows,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", default="../shared/data")
    ap.add_argument("--horizons", default="3", help="comma-separated horizons, s")
    ap.add_argument("--calls", type=int, default=400)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    try:  # single-threaded BLAS, as the benchmarks are
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    result = compare(Path(args.data_dir), tuple(float(h) for h in args.horizons.split(",")), args.calls)
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
