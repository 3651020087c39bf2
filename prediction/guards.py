"""Bounds and hardening for everything the tool reads or writes (untrusted input must fail
cleanly, never crash or exhaust the machine).

* :class:`DataFormatError` — a malformed input file; the message names the file, the row or element
  and what is wrong. A ``ValueError``, so the CLI prints it as one line.
* :func:`check_file_size` — files larger than a configurable limit are refused before they are read.
  Defaults: :data:`MAX_CSV_BYTES` for trajectory tables, :data:`MAX_XML_BYTES` for XML, overridable per
  call or with the environment variable ``LEVELK_ACC_MAX_INPUT_MB`` (one limit for every kind).
* :func:`check_xml_safe` — XML is refused if it declares a DTD (``<!DOCTYPE``) or entities: that is
  what "billion laughs" and external-entity (XXE) attacks need, and no CommonRoad file uses either.
  The check parses with ``defusedxml`` (DTDs, entities and external references forbidden) before any
  other XML library sees the bytes.
* :func:`inside` — an output path must stay inside the chosen output folder.
* :func:`check_count` — absurd counts (vehicles, samples, horizon) are refused with the limit named.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "MAX_CSV_BYTES",
    "MAX_HORIZON_S",
    "MAX_VEHICLES_PER_SCENE",
    "MAX_XML_BYTES",
    "DataFormatError",
    "check_count",
    "check_file_size",
    "check_xml_safe",
    "inside",
]

MAX_CSV_BYTES = 2 * 1024**3  # bytes; a full 15-min NGSIM file is about 0.2 GB
MAX_XML_BYTES = 64 * 1024**2  # bytes; CommonRoad scenarios are a few MB
MAX_VEHICLES_PER_SCENE = 2000  # a 2 km six-lane jam holds about 1,500 vehicles
MAX_HORIZON_S = 60.0  # s; maneuver horizons are a few seconds


class DataFormatError(ValueError):
    """An input file is malformed: the message names the file, the row/element and the problem."""


def _limit(default: int, override: int | None) -> int:
    if override is not None:
        return int(override)
    env = os.environ.get("LEVELK_ACC_MAX_INPUT_MB")
    if env:
        try:
            return int(float(env) * 1024**2)
        except ValueError:
            raise ValueError(f"LEVELK_ACC_MAX_INPUT_MB must be a number of MB, got {env!r}") from None
    return default


def check_file_size(path: str | Path, max_bytes: int | None = None, default: int = MAX_CSV_BYTES) -> int:
    """Size of ``path`` in bytes; :class:`DataFormatError` if it is missing or above the limit."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not path.is_file():
        raise DataFormatError(f"{path}: not a regular file")
    limit = _limit(default, max_bytes)
    if size > limit:
        raise DataFormatError(
            f"{path}: {size} bytes is larger than the {limit}-byte input limit "
            "(raise it with LEVELK_ACC_MAX_INPUT_MB if the file is trusted)"
        )
    return size


def check_xml_safe(path: str | Path, max_bytes: int | None = None) -> bytes:
    """The bytes of an XML file after checking it is bounded and declares no DTD or entity.

    Raises :class:`DataFormatError` naming the file and the construct found.
    """
    path = Path(path)
    check_file_size(path, max_bytes, default=MAX_XML_BYTES)
    data = path.read_bytes()
    head = data.lstrip()[:1]
    if head and head not in (b"<", b"\xef"):  # UTF-8 BOM allowed
        raise DataFormatError(f"{path}: not an XML document (starts with {data[:20]!r})")
    lowered = data.lower()
    for construct in (b"<!doctype", b"<!entity"):
        at = lowered.find(construct)
        if at >= 0:
            line = data.count(b"\n", 0, at) + 1
            raise DataFormatError(
                f"{path}: line {line}: XML with a {construct[2:].decode().upper()} declaration is refused "
                "(entity expansion and external entities are disabled)"
            )
    try:
        import defusedxml.ElementTree as det
        from defusedxml import DefusedXmlException
    except ImportError:  # pragma: no cover - defusedxml is a dependency; the byte scan above still holds
        return data
    try:
        det.fromstring(data, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except DefusedXmlException as exc:
        raise DataFormatError(f"{path}: unsafe XML refused: {exc}") from None
    except Exception as exc:  # ParseError carries the position
        raise DataFormatError(f"{path}: not well-formed XML: {exc}") from None
    return data


def inside(folder: str | Path, relative: str | Path) -> Path:
    """``folder / relative``, refused if it resolves outside ``folder`` (``..``, absolute, links)."""
    base = Path(folder).resolve()
    target = (base / relative).resolve()
    if target != base and base not in target.parents:
        raise ValueError(f"output path {relative!s} escapes the output folder {base}")
    return target


def check_count(what: str, value: float, limit: float) -> None:
    """Refuse ``value`` above ``limit`` with a message naming both."""
    if value > limit:
        raise ValueError(f"{what} = {value} is above the limit of {limit}")
