"""Recorded (or simulated) traffic as per-vehicle time series: :class:`Track` and :class:`TrackSet`.

One type for every source. The NGSIM and CommonRoad loaders (:mod:`prediction.data.ngsim`,
:mod:`prediction.data.commonroad`) produce it, and the closed-loop simulator logs its traffic into it, so the
same features, labels, packaging and fusion training run on real and simulated traffic alike.

Conventions (those of :mod:`vehicle_models.scene`, SI throughout):

* ``t`` — absolute time of each sample, s, strictly increasing with a uniform step ``TrackSet.dt``
  (within 1 % of the step). Two tracks of a set share the clock: a sample at ``t`` in one track and a
  sample at ``t`` in another are simultaneous. Time stamps are snapped to the frame grid
  ``frame = round(t / dt)``.
* ``x`` — front-bumper longitudinal position along the road, m.
* ``y`` — lateral centre from the right road edge, m, positive to the left.
* ``v`` — longitudinal speed as the source gives it, m/s (NGSIM ``v_Vel`` is noisy: the prediction
  features recompute speed from positions); ``a`` — acceleration, m/s².
* ``lane`` — internal lane index, 0 = rightmost, valid on ``TrackSet.road``.
* ``length``, ``width`` — body size, m (one value per vehicle).

A :class:`TrackSet` also carries where it came from (``source``: a file path or e.g.
``"simulation:seed=3"``), free-form ``provenance`` (key → text: data set, citation, licence, loader
version) and ``notes``: one line for every assumption the loader filled in (assumed length, lateral
position at the lane centre, dropped rows and why). The notes are meant to be reported.

Building scenes: :meth:`TrackSet.scene_at` gives the :class:`~vehicle_models.scene.Scene` at one time
(the vehicles present at that frame; speeds clipped at 0 since a scene does not allow reversing;
lateral speed by a backward difference, so nothing from the future enters a scene).

For the simulator: build one :class:`Track` per vehicle from its logged arrays and wrap them in a
``TrackSet(road=..., tracks=..., dt=..., source="simulation:...")``; nothing else is required.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from vehicle_models.scene import Road, Scene, VehicleState

__all__ = ["Track", "TrackSet"]

# Relative tolerance on the sample step: a track whose steps differ from ``dt`` by more is refused.
_STEP_TOL = 0.01


def _as_float_array(owner: str, name: str, value: object, n: int | None) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if n is not None and arr.size != n:
        raise ValueError(f"{owner}.{name} has {arr.size} samples, t has {n}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{owner}.{name}[{bad}] is not finite ({arr[bad]})")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Track:
    """One vehicle's time series (SI; see the module docstring). Arrays have shape ``(T,)``, T ≥ 1."""

    vehicle_id: int
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    v: np.ndarray
    a: np.ndarray
    lane: np.ndarray
    length: float = 4.5
    width: float = 1.8

    def __post_init__(self) -> None:
        if not isinstance(self.vehicle_id, (int, np.integer)) or isinstance(self.vehicle_id, bool):
            raise ValueError(f"Track.vehicle_id must be an integer, got {self.vehicle_id!r}")
        owner = f"Track[{int(self.vehicle_id)}]"
        object.__setattr__(self, "vehicle_id", int(self.vehicle_id))
        t = _as_float_array(owner, "t", self.t, None)
        if t.size == 0:
            raise ValueError(f"{owner}: needs at least one sample")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise ValueError(f"{owner}.t must be strictly increasing (sample {bad}: {t[bad - 1]} → {t[bad]})")
        object.__setattr__(self, "t", t)
        for name in ("x", "y", "v", "a"):
            object.__setattr__(self, name, _as_float_array(owner, name, getattr(self, name), t.size))
        lane_f = np.asarray(self.lane, dtype=float).reshape(-1)
        if lane_f.size != t.size:
            raise ValueError(f"{owner}.lane has {lane_f.size} samples, t has {t.size}")
        if not np.all(np.isfinite(lane_f)) or np.any(lane_f != np.round(lane_f)):
            raise ValueError(f"{owner}.lane must hold integers")
        lane = lane_f.astype(np.int64)
        lane.setflags(write=False)
        object.__setattr__(self, "lane", lane)
        for name in ("length", "width"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{owner}.{name} must be positive, got {value}")
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return self.t.size

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def equals(self, other: Track) -> bool:
        """Exact equality of id, size and every sample (the lossless round-trip check)."""
        return (
            self.vehicle_id == other.vehicle_id
            and self.length == other.length
            and self.width == other.width
            and all(
                np.array_equal(getattr(self, n), getattr(other, n)) for n in ("t", "x", "y", "v", "a", "lane")
            )
        )

    def slice(self, start: int, stop: int) -> Track:
        """Samples ``start:stop`` (index range) as a new track."""
        return Track(
            self.vehicle_id,
            self.t[start:stop],
            self.x[start:stop],
            self.y[start:stop],
            self.v[start:stop],
            self.a[start:stop],
            self.lane[start:stop],
            self.length,
            self.width,
        )


@dataclass(frozen=True, eq=False)
class TrackSet:
    """Tracks of the vehicles on one road over one period, with their provenance.

    Parameters
    ----------
    road
        The road (lanes, lane width, speed limit; ``numbering`` records the source's lane labels).
    tracks
        One :class:`Track` per vehicle; ids unique.
    dt
        Sample step of every track, s.
    source
        Where the data came from (file path, or ``"simulation:..."``).
    provenance
        Free-form key → text (data set, citation, licence, loader).
    notes
        One line per assumption filled in or row dropped by the loader.
    """

    road: Road
    tracks: tuple[Track, ...]
    dt: float
    source: str = ""
    provenance: Mapping[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.road, Road):
            raise ValueError(f"TrackSet.road must be a Road, got {type(self.road).__name__}")
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"TrackSet.dt must be a positive number of seconds, got {self.dt!r}")
        object.__setattr__(self, "dt", float(self.dt))
        tracks = tuple(self.tracks)
        seen: set[int] = set()
        for i, tr in enumerate(tracks):
            if not isinstance(tr, Track):
                raise ValueError(f"TrackSet.tracks[{i}] must be a Track, got {type(tr).__name__}")
            if tr.vehicle_id in seen:
                raise ValueError(f"TrackSet.tracks: duplicate vehicle id {tr.vehicle_id}")
            seen.add(tr.vehicle_id)
            if len(tr) > 1:
                steps = np.diff(tr.t)
                if np.any(np.abs(steps - self.dt) > _STEP_TOL * self.dt):
                    k = int(np.flatnonzero(np.abs(steps - self.dt) > _STEP_TOL * self.dt)[0])
                    raise ValueError(
                        f"TrackSet: track {tr.vehicle_id} has a step of {steps[k]:.4g} s at sample {k + 1}, "
                        f"not dt = {self.dt} s (split tracks at gaps)"
                    )
            bad = (tr.lane < 0) | (tr.lane >= self.road.n_lanes)
            if np.any(bad):
                k = int(np.flatnonzero(bad)[0])
                raise ValueError(
                    f"TrackSet: track {tr.vehicle_id} is in lane {tr.lane[k]} at t={tr.t[k]:.2f} s, "
                    f"which a {self.road.n_lanes}-lane road does not have"
                )
        object.__setattr__(self, "tracks", tracks)
        object.__setattr__(self, "provenance", {str(k): str(v) for k, v in dict(self.provenance).items()})
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))

    # --- access ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.tracks)

    def __iter__(self) -> Iterator[Track]:
        return iter(self.tracks)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(tr.vehicle_id for tr in self.tracks)

    @cached_property
    def _by_id(self) -> dict[int, int]:
        return {tr.vehicle_id: i for i, tr in enumerate(self.tracks)}

    def track(self, vehicle_id: int) -> Track:
        """The track of one vehicle (``KeyError`` naming the id)."""
        try:
            return self.tracks[self._by_id[vehicle_id]]
        except KeyError:
            where = self.source or "this track set"
            raise KeyError(f"vehicle {vehicle_id} has no track in {where}") from None

    def frame_of(self, time: float | np.ndarray) -> np.ndarray | int:
        """Frame number(s) ``round(t / dt)``."""
        out = np.rint(np.asarray(time, dtype=float) / self.dt).astype(np.int64)
        return int(out) if out.ndim == 0 else out

    @cached_property
    def _frames(self) -> dict[int, list[tuple[int, int]]]:
        """frame → [(track index, sample index)], built once."""
        index: dict[int, list[tuple[int, int]]] = {}
        for ti, tr in enumerate(self.tracks):
            for si, f in enumerate(self.frame_of(tr.t).tolist()):
                index.setdefault(f, []).append((ti, si))
        return index

    def frames(self) -> np.ndarray:
        """Sorted frame numbers at which at least one vehicle is present."""
        return np.array(sorted(self._frames), dtype=np.int64)

    def times(self) -> np.ndarray:
        """Sorted sample times (s) at which at least one vehicle is present."""
        return self.frames() * self.dt

    @property
    def start(self) -> float:
        return min(tr.start for tr in self.tracks) if self.tracks else 0.0

    @property
    def end(self) -> float:
        return max(tr.end for tr in self.tracks) if self.tracks else 0.0

    # --- scenes ---------------------------------------------------------------------------------
    def vehicle_state(self, vehicle_id: int, sample: int) -> VehicleState:
        """The state of one vehicle at one of its samples (speed clipped at 0; lateral speed by a
        backward difference, 0 at the first sample)."""
        return self._state(self.track(vehicle_id), sample)

    def _state(self, tr: Track, si: int) -> VehicleState:
        vy = (tr.y[si] - tr.y[si - 1]) / (tr.t[si] - tr.t[si - 1]) if si > 0 else 0.0
        return VehicleState(
            id=tr.vehicle_id,
            x=float(tr.x[si]),
            y=float(tr.y[si]),
            lane=int(tr.lane[si]),
            v=max(float(tr.v[si]), 0.0),  # a scene does not allow reversing; sources show noise below 0
            a=float(tr.a[si]),
            length=tr.length,
            width=tr.width,
            vy=float(vy),
        )

    def scene_at(self, time: float, ego_id: int | None = None) -> Scene:
        """The scene at ``time`` (s, snapped to the nearest frame): every vehicle present then.

        ``ego_id`` must be present if given. An empty scene is returned where nobody is present.
        """
        members = self._frames.get(int(self.frame_of(time)), [])
        vehicles = tuple(self._state(self.tracks[ti], si) for ti, si in members)
        t = float(self.frame_of(time) * self.dt)
        return Scene(time=t, road=self.road, vehicles=vehicles, ego_id=ego_id)

    def scenes(self, times: Iterable[float] | None = None) -> Iterator[Scene]:
        """Scenes at ``times`` (default: every frame), in the order given."""
        for t in self.times() if times is None else times:
            yield self.scene_at(float(t))

    # --- derived sets ---------------------------------------------------------------------------
    def subset(self, vehicle_ids: Iterable[int]) -> TrackSet:
        """Only the tracks of ``vehicle_ids`` (same road, source, provenance and notes)."""
        keep = set(vehicle_ids)
        return self._with_tracks(tuple(tr for tr in self.tracks if tr.vehicle_id in keep))

    def _with_tracks(self, tracks: Sequence[Track], note: str | None = None) -> TrackSet:
        notes = self.notes + ((note,) if note else ())
        return TrackSet(self.road, tuple(tracks), self.dt, self.source, self.provenance, notes)

    def equals(self, other: TrackSet) -> bool:
        """Exact equality of road, step, source, provenance, notes and every track."""
        return (
            self.road == other.road
            and self.dt == other.dt
            and self.source == other.source
            and dict(self.provenance) == dict(other.provenance)
            and self.notes == other.notes
            and len(self.tracks) == len(other.tracks)
            and all(a.equals(b) for a, b in zip(self.tracks, other.tracks, strict=True))
        )

    @property
    def name(self) -> str:
        """A short name for reports: the file name of the source, or the source itself."""
        return self.source.replace("\\", "/").rsplit("/", 1)[-1] or "tracks"
