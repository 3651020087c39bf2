"""Model files that load without running code (a model file may come from anywhere:
loading it must not execute what it holds).

A model file is a ZIP archive with exactly two members:

* ``metadata.json`` — plain JSON: ``format`` (:data:`MODEL_FORMAT`), ``format_version``
  (:data:`FORMAT_VERSION`), ``levelk_acc_version`` (the project version that wrote it), ``created``,
  ``sources`` (training data: path, size and SHA-256 of each file), ``payload_sha256`` (SHA-256 of the
  other member) and free ``info`` (configuration, validation scores);
* ``payload.skops`` — the estimators, in the ``skops.io`` format, which never unpickles: it rebuilds
  only types from an explicit trusted list.

Loading reads and checks the metadata first — format, version compatibility, the payload's hash,
member sizes — and refuses with the reason before touching the payload; the payload is then loaded
with :data:`TRUSTED_TYPES` and nothing else: a file that asks for any other type is refused with a
message naming the type (checked with ``skops.io.get_untrusted_types`` before loading). A pickle or
joblib file is not a ZIP with these members and is refused without being unpickled.

Compatibility rule: the same ``format_version`` is required, and the writing project's version must have
the same major.minor as this one (``0.1.x`` reads ``0.1.y``): a model from an incompatible version is
refused with both versions named, not silently misread.

Format versions (:data:`FORMAT_HISTORY`): 1 stored the SVM as an ensemble of three calibrated SVCs; 2
stores one SVC with sigmoids fitted on out-of-fold decision values, plus the same model as plain
arrays for the fast prediction path (``prediction.svm``). A format-1 file is refused with that reason
and the command that retrains it.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from prediction.guards import check_file_size
from vehicle_models._version import __version__

__all__ = [
    "FORMAT_HISTORY",
    "FORMAT_VERSION",
    "MODEL_FORMAT",
    "TRUSTED_TYPES",
    "ModelFileError",
    "file_sha256",
    "read_model_file",
    "write_model_file",
]

MODEL_FORMAT = "levelk-acc-maneuver-model"
FORMAT_VERSION = 2
FORMAT_HISTORY: dict[int, str] = {
    1: "the SVM was an ensemble of 3 calibrated SVCs without the arrays of the fast prediction path",
    2: "one SVC + sigmoids on out-of-fold decision values, with the arrays of the fast prediction path",
}
MAX_MODEL_BYTES = 512 * 1024**2  # bytes, per member and for the file
# The only types a model payload may rebuild besides the built-ins skops always trusts. A file names
# them by module path: moving one of these classes (e.g. prediction.svm.SVMManeuverClassifier) breaks the
# files already written unless the old path is mapped to the new one here or FORMAT_VERSION is bumped.
TRUSTED_TYPES: tuple[str, ...] = (
    "prediction.svm.SVMManeuverClassifier",
    "sklearn.calibration._CalibratedClassifier",
    "sklearn.calibration._SigmoidCalibration",
    "sklearn.calibration.CalibratedClassifierCV",
    "sklearn.model_selection._split.StratifiedKFold",
    "sklearn.pipeline.Pipeline",
    "sklearn.preprocessing._data.StandardScaler",
    "sklearn.svm._classes.SVC",
    "sklearn.linear_model._logistic.LogisticRegression",
)


class ModelFileError(ValueError):
    """A model file is refused: the message says which file and why."""


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _source_records(sources: Sequence[str | Path]) -> list[dict[str, Any]]:
    out = []
    for s in sources:
        p = Path(str(s).split("#", 1)[0])
        rec: dict[str, Any] = {"path": str(s)}
        if p.is_file():
            rec["bytes"] = p.stat().st_size
            rec["sha256"] = file_sha256(p)
        out.append(rec)
    return out


def write_model_file(
    path: str | Path,
    payload: Mapping[str, Any],
    *,
    sources: Sequence[str | Path] = (),
    info: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``payload`` (a dict of estimators, numbers, strings, arrays) as a model file."""
    import skops.io as sio

    blob = sio.dumps(dict(payload))
    untrusted = set(sio.get_untrusted_types(data=blob)) - set(TRUSTED_TYPES)
    if untrusted:  # refuse to write what we would refuse to read
        raise ModelFileError(f"{path}: payload holds types outside the trusted list: {sorted(untrusted)}")
    meta = {
        "format": MODEL_FORMAT,
        "format_version": FORMAT_VERSION,
        "levelk_acc_version": __version__,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "sources": _source_records(sources),
        "payload_sha256": hashlib.sha256(blob).hexdigest(),
        "info": dict(info or {}),
    }
    path = Path(path)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(
            "metadata.json", json.dumps(meta, indent=2, sort_keys=True, allow_nan=False, default=float)
        )
        zf.writestr("payload.skops", blob)
    return path


def _compatible(version: str) -> bool:
    def major_minor(v: str) -> tuple[str, ...]:
        return tuple(v.split(".")[:2])

    return major_minor(str(version)) == major_minor(__version__)


def read_model_file(
    path: str | Path, max_bytes: int = MAX_MODEL_BYTES
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(payload, metadata)`` of a model file, after every check in the module docstring."""
    import skops.io as sio

    path = Path(path)
    check_file_size(path, max_bytes, default=MAX_MODEL_BYTES)
    if not zipfile.is_zipfile(path):
        raise ModelFileError(
            f"{path}: not a levelk-acc model file (expected a ZIP with metadata.json and payload.skops; "
            "pickle/joblib files are refused because loading them can run code)"
        )
    try:
        with zipfile.ZipFile(path) as zf:
            names = sorted(zf.namelist())
            if names != ["metadata.json", "payload.skops"]:
                raise ModelFileError(
                    f"{path}: unexpected members {names} (want metadata.json, payload.skops)"
                )
            for zi in zf.infolist():
                if zi.file_size > max_bytes:
                    raise ModelFileError(
                        f"{path}: member {zi.filename} unpacks to {zi.file_size} bytes (limit {max_bytes})"
                    )
            meta_raw = zf.read("metadata.json")
            blob = zf.read("payload.skops")
    except ModelFileError:
        raise
    # a damaged archive fails in zipfile or zlib with these (bad headers, bad deflate data, an
    # unsupported compression method or an encrypted member)
    except (
        zipfile.BadZipFile,
        zlib.error,
        OSError,
        EOFError,
        NotImplementedError,
        RuntimeError,
        ValueError,
    ) as exc:
        raise ModelFileError(f"{path}: damaged model file: {type(exc).__name__}: {exc}") from None
    try:
        meta = json.loads(meta_raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ModelFileError(f"{path}: metadata.json is not valid JSON: {exc}") from None
    found = meta.get("format") if isinstance(meta, dict) else meta
    if not isinstance(meta, dict) or found != MODEL_FORMAT:
        raise ModelFileError(f"{path}: metadata format is {found!r}, not {MODEL_FORMAT}")
    if meta.get("format_version") != FORMAT_VERSION:
        found_v = meta.get("format_version")
        known = isinstance(found_v, (int, str)) and found_v in FORMAT_HISTORY  # JSON may hold a list here
        why = f" (format {found_v}: {FORMAT_HISTORY[found_v]})" if known else ""
        raise ModelFileError(
            f"{path}: model format version {found_v!r} is not supported by levelk-acc "
            f"{__version__} (reads format version {FORMAT_VERSION}: {FORMAT_HISTORY[FORMAT_VERSION]}){why}; "
            "retrain the model with this version (levelk-acc train …; the default simulation model "
            "is retrained automatically under a new cache name)"
        )
    written = str(meta.get("levelk_acc_version", "?"))
    if not _compatible(written):
        raise ModelFileError(
            f"{path}: written by levelk-acc {written}, incompatible with this levelk-acc {__version__} "
            "(major.minor must match); retrain the model with this version"
        )
    if hashlib.sha256(blob).hexdigest() != meta.get("payload_sha256"):
        raise ModelFileError(f"{path}: payload hash does not match metadata.json (file altered or damaged)")
    try:
        untrusted = sio.get_untrusted_types(data=blob)
    except Exception as exc:
        raise ModelFileError(f"{path}: payload is not a skops archive: {exc}") from None
    refused = sorted(set(untrusted) - set(TRUSTED_TYPES))
    if refused:
        raise ModelFileError(f"{path}: refused: the payload asks for untrusted type(s) {', '.join(refused)}")
    try:
        payload = sio.loads(blob, trusted=list(untrusted))
    except Exception as exc:
        raise ModelFileError(f"{path}: payload cannot be loaded: {type(exc).__name__}: {exc}") from None
    if not isinstance(payload, dict):
        raise ModelFileError(f"{path}: payload is a {type(payload).__name__}, not a dict")
    return payload, meta


def dumps_for_test(payload: Mapping[str, Any], meta: Mapping[str, Any]) -> bytes:  # pragma: no cover
    """A model file's bytes with a given metadata (tests craft bad files with it)."""
    import skops.io as sio

    blob = sio.dumps(dict(payload))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("metadata.json", json.dumps(dict(meta)))
        zf.writestr("payload.skops", blob)
    return buf.getvalue()
