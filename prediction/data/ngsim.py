"""NGSIM trajectory CSV → :class:`~prediction.data.tracks.TrackSet` (feet → SI at load).

Accepted columns (case-insensitive NGSIM names; extra columns are ignored):

* required: ``Vehicle_ID``, ``Frame_ID``, ``Local_Y`` (front-centre longitudinal position),
  ``Lane_ID`` (1 = leftmost, NGSIM's numbering);
* optional: ``Local_X`` (lateral position of the front centre from the *left* edge of the section),
  ``v_Vel``, ``v_Acc``, ``v_Length``, ``v_Width``, ``Location`` (the combined public file holds
  several roads; one is selected per track set). ``Total_Frames, Global_Time, Global_X, Global_Y,
  v_Class, Preceding, Following, Space_Headway, Time_Headway`` may be present and are not needed.

Units: NGSIM publishes feet, ft/s and ft/s²; ``units="auto"`` (the default) takes those for files with
NGSIM column names. ``units="m"`` reads metric tables with the same names. Frames are 0.1 s apart
(``frame_dt``). Everything is converted once, here, with :mod:`vehicle_models.units`.

Assumptions filled in (each reported in ``TrackSet.notes`` when used):

* no ``Local_X`` → the vehicle rides on its lane's centre line (``y = lane centre``), so a lane change
  shows only as a lane step, and lateral-motion features carry no warning before the crossing;
* no ``v_Length`` / ``v_Width`` → 4.5 m × 1.8 m (NGSIM I-80 passenger cars average about 4.5 m);
* no ``v_Vel`` → backward finite difference of ``Local_Y``; no ``v_Acc`` → backward difference of the
  speed (both causal: nothing from the future enters a recorded state);
* lane width 12 ft (3.6576 m, the US interstate standard of NGSIM's sections) unless given; the lateral
  position is ``y = n_lanes·lane_width − Local_X``.

Lanes: labels 1…``max_lane_label`` (default 8: US-101 has 5 main lanes, an auxiliary lane 6, on-ramp 7
and off-ramp 8; I-80 has lanes 1–6 and on-ramp 7) are lanes of the road, and the road has as many lanes
as the largest label present. Other labels are dropped with a note. In particular **lane 9 of the
Coifman & Li I-80 file is dropped** (revisited when map features came, still dropped): its meaning is
undocumented; its 4 vehicles (327 of the file's rows in frames 1–6000) run the whole 84 m section in
it and none of them, nor any other vehicle, ever crosses between it and lane 6 in 10 minutes (the file
has 63 confirmed crossings among lanes 1–6), so it behaves as a separate carriageway (a shoulder or a
ramp behind a barrier), not as a lane the game could offer as a right lane change; and counting it as
lanes 7–9 would invent two empty lanes between it and lane 6. Its vehicles, riding beside lane 6 on
the far side of whatever separates them, are no neighbours a lane-6 driver reacts to either.
``extra_lanes`` keeps such labels as further right lanes instead.

**Lane extents** (``lane_extents``): NGSIM has no map, but its on-ramp and auxiliary lanes
show where they run. A lane whose recorded positions (1st–99th percentile of the front bumper of the
rows in it, at least ``min_lane_rows`` rows) begin more than ``extent_tolerance`` (10 m) after the
section's first position, and most of whose vehicles (≥ ``exit_share``) were seen upstream of that
(they moved into it), *starts* there (``Road.lane_starts``: a lane added inside the section, e.g. the
off-ramp's deceleration lane); one whose positions end more than 10 m before the section's last
position while most of its vehicles drive on downstream (they left it) *ends* there
(``Road.lane_ends``: an on-ramp's acceleration lane merging, a lane drop). A lane that starts inside
the section and in which most of its vehicles end their tracks leads off the road: an **exit** at its
last position (``Road.exits``, "lane <label> exit"). The evidence rule keeps sparse data from making
features of the data's own edges (a lane whose few vehicles simply left the camera's view). The main
lanes of the bundled Coifman file cover the whole section: no features there.

Malformed input raises :class:`~prediction.guards.DataFormatError` naming the file, the line and what is
wrong: a missing required column, a row with the wrong number of fields, a non-numeric or non-finite
value, a frame of a vehicle that is not after its previous one (a frame out of order, or a conflicting
duplicate; identical duplicate rows are dropped with a note), unknown units, a file over the size limit.

Gaps in a vehicle's frames of up to ``max_gap_s`` are filled by linear interpolation (noted); at a
longer gap the track is split and the later part gets a new id above every id in the file (noted).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prediction.data.tracks import Track, TrackSet
from prediction.guards import MAX_VEHICLES_PER_SCENE, DataFormatError, check_file_size
from vehicle_models import units
from vehicle_models.scene import LaneNumbering, Road

__all__ = ["NGSIM_COLUMNS", "NgsimOptions", "load_ngsim_csv", "load_ngsim_csv_all", "write_ngsim_csv"]

NGSIM_COLUMNS = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Class",
    "v_Vel",
    "v_Acc",
    "Lane_ID",
    "Preceding",
    "Following",
    "Space_Headway",
    "Time_Headway",
)
REQUIRED = ("vehicle_id", "frame_id", "local_y", "lane_id")
OPTIONAL = ("local_x", "v_vel", "v_acc", "v_length", "v_width")
NGSIM_LANE_WIDTH = 12.0  # ft, lane width of the NGSIM sections
ASSUMED_LENGTH = 4.5  # m, mean NGSIM I-80 car (REFERENCES / data README)
ASSUMED_WIDTH = 1.8  # m, a typical passenger car
KNOWN_UNITS = ("auto", "ft", "m")
NGSIM_SPEED_LIMIT = float(units.mph_to_mps(65.0))  # m/s, 65 mph on both NGSIM freeways


@dataclass(frozen=True)
class NgsimOptions:
    """How to read an NGSIM table (see the module docstring for what each assumption means)."""

    frame_dt: float = 0.1  # s per frame
    units: str = "auto"  # "auto" (NGSIM names → feet), "ft" or "m"
    lane_width: float | None = None  # m; None → 12 ft
    max_lane_label: int = 8  # labels above are not lanes of the road (dropped)
    extra_lanes: bool = False  # keep labels above max_lane_label as further right lanes
    n_lanes: int | None = None  # None → the largest lane label kept
    speed_limit: float = NGSIM_SPEED_LIMIT  # m/s
    assumed_length: float = ASSUMED_LENGTH  # m
    assumed_width: float = ASSUMED_WIDTH  # m
    max_gap_s: float = 1.0  # s, longer gaps split a track
    location: str | None = None  # value of a Location column to keep
    max_bytes: int | None = None  # file size limit (None: prediction.guards default)
    lane_extents: bool = True  # lanes that start/end inside the section, exits (module docstring)
    extent_tolerance: float = 10.0  # m
    min_lane_rows: int = 20
    exit_share: float = 0.5

    def __post_init__(self) -> None:
        if self.units not in KNOWN_UNITS:
            raise ValueError(f"unknown units {self.units!r}; one of {', '.join(KNOWN_UNITS)}")
        if not (math.isfinite(self.frame_dt) and self.frame_dt > 0):
            raise ValueError(f"NgsimOptions.frame_dt must be positive, got {self.frame_dt}")
        if self.max_lane_label < 1:
            raise ValueError("NgsimOptions.max_lane_label must be at least 1")


def _brief(text: str, limit: int = 200) -> str:
    """``text`` on one line and at most ``limit`` characters: a header that swallowed the file (an
    unclosed quote) must not turn the error into a page of data."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit] + "…"


def _fail(path: Path, line: int | None, what: str) -> DataFormatError:
    where = f"{path}: line {line}: " if line is not None else f"{path}: "
    return DataFormatError(where + what)


def _read_table(path: Path, opts: NgsimOptions) -> tuple[list[str], dict[str, list[str]], np.ndarray]:
    """Header (as written), the needed columns as strings and each row's file line."""
    check_file_size(path, opts.max_bytes)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _fail(path, None, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise _fail(path, 1, "empty file: no header row") from None
    except csv.Error as exc:
        raise _fail(path, 1, f"not CSV: {exc}") from None
    names = [h.strip().lower() for h in header]
    missing = [c for c in REQUIRED if c not in names]
    if missing:
        raise _fail(
            path,
            1,
            "missing required column(s) "
            + ", ".join(NGSIM_COLUMNS[[c.lower() for c in NGSIM_COLUMNS].index(m)] for m in missing)
            + f"; found {_brief(', '.join(h.strip() for h in header))}",
        )
    dup = sorted({n for n in names if names.count(n) > 1 and n in (*REQUIRED, *OPTIONAL, "location")})
    if dup:
        raise _fail(path, 1, f"column(s) {', '.join(dup)} appear more than once")
    wanted = [c for c in (*REQUIRED, *OPTIONAL, "location") if c in names]
    idx = {c: names.index(c) for c in wanted}
    cols: dict[str, list[str]] = {c: [] for c in wanted}
    line_of: list[int] = []
    n_fields = len(header)
    try:
        for row in reader:
            if not row or (len(row) == 1 and not row[0].strip()):
                continue  # blank line
            if len(row) != n_fields:
                raise _fail(path, reader.line_num, f"{len(row)} fields, the header has {n_fields}")
            for c, i in idx.items():
                cols[c].append(row[i])
            line_of.append(reader.line_num)
    except csv.Error as exc:
        raise _fail(path, reader.line_num, f"not CSV: {exc}") from None
    return [h.strip() for h in header], cols, np.array(line_of, dtype=np.int64)


def _numeric(path: Path, name: str, values: list[str], lines: np.ndarray) -> np.ndarray:
    try:
        arr = np.array(values, dtype=float)
    except ValueError:
        for k, s in enumerate(values):
            try:
                float(s)
            except ValueError:
                raise _fail(path, int(lines[k]), f"column {name}: {s!r} is not a number") from None
        raise  # pragma: no cover - unreachable
    bad = ~np.isfinite(arr)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise _fail(path, int(lines[k]), f"column {name}: {values[k]!r} is not a finite number")
    return arr


def load_ngsim_csv(path: str | Path, options: NgsimOptions | None = None) -> TrackSet:
    """Read one road's NGSIM CSV (see the module docstring); the file must hold one location or
    ``options.location`` must select one."""
    sets = load_ngsim_csv_all(path, options)
    if len(sets) > 1:
        names = ", ".join(ts.provenance.get("location", "?") for ts in sets)
        raise DataFormatError(f"{path}: holds several locations ({names}); choose one with location=")
    return sets[0]


def _fast_table(path: Path, opts: NgsimOptions) -> tuple[list[str], dict[str, np.ndarray]] | None:
    """The needed numeric columns with NumPy's reader, or ``None`` when anything is unusual (then the
    checking reader runs and names the line at fault). About ten times faster on clean files."""
    check_file_size(path, opts.max_bytes)
    try:
        with path.open(encoding="utf-8-sig") as fh:
            header = next(csv.reader([fh.readline()]))
    except (UnicodeDecodeError, csv.Error, StopIteration):
        return None
    names = [h.strip().lower() for h in header]
    if "location" in names or any(c not in names for c in REQUIRED) or len(set(names)) != len(names):
        return None
    wanted = [c for c in (*REQUIRED, *OPTIONAL) if c in names]
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an empty file warns; the checking reader reports it
            data = np.loadtxt(
                path,
                delimiter=",",
                skiprows=1,
                usecols=[names.index(c) for c in wanted],
                dtype=float,
                ndmin=2,
            )
    except (ValueError, UnicodeDecodeError):
        return None
    if data.shape[0] == 0 or not np.all(np.isfinite(data)):
        return None
    return [h.strip() for h in header], {c: data[:, i] for i, c in enumerate(wanted)}


def load_ngsim_csv_all(path: str | Path, options: NgsimOptions | None = None) -> list[TrackSet]:
    """Read an NGSIM CSV into one track set per location (one unless a ``Location`` column has several)."""
    opts = options or NgsimOptions()
    path = Path(path)
    fast = _fast_table(path, opts)
    if fast is not None:
        unit = "ft" if opts.units == "auto" else opts.units
        header, num = fast
        lines = np.arange(2, num["vehicle_id"].size + 2)  # no blank line: data row k is line k + 2
        try:
            return [_build(path, num, lines, unit, opts, None, header)]
        except DataFormatError:
            pass  # re-read with the checking reader, whose line numbers are exact
    header, cols, lines = _read_table(path, opts)
    n_rows = len(cols["vehicle_id"])
    if n_rows == 0:
        raise _fail(path, 2, "no data rows")
    if opts.units == "auto":
        unit = "ft"  # NGSIM names, NGSIM units (the public data set is in feet)
    else:
        unit = opts.units
    locations = cols.pop("location", None)
    if locations is not None:
        loc_arr = np.array([s.strip() for s in locations])
        values = sorted(set(loc_arr.tolist()))
        if opts.location is not None:
            if opts.location not in values:
                have = ", ".join(values)
                raise _fail(path, None, f"location {opts.location!r} not in the file (has {have})")
            values = [opts.location]
    else:
        loc_arr = None
        values = [None]
    num = {c: _numeric(path, c, v, lines) for c, v in cols.items()}
    out = []
    for loc in values:
        mask = np.ones(n_rows, bool) if loc is None else (loc_arr == loc)
        out.append(_build(path, {c: a[mask] for c, a in num.items()}, lines[mask], unit, opts, loc, header))
    return out


def _build(
    path: Path,
    num: dict[str, np.ndarray],
    lines: np.ndarray,
    unit: str,
    opts: NgsimOptions,
    location: str | None,
    header: list[str],
) -> TrackSet:
    notes: list[str] = []
    to_m = units.ft_to_m if unit == "ft" else (lambda v: np.asarray(v, dtype=float))
    vid = num["vehicle_id"]
    frame = num["frame_id"]
    for name, arr in (("Vehicle_ID", vid), ("Frame_ID", frame), ("Lane_ID", num["lane_id"])):
        frac = arr != np.round(arr)
        if np.any(frac):
            k = int(np.flatnonzero(frac)[0])
            raise _fail(path, int(lines[k]), f"column {name}: {arr[k]} is not an integer")
    vid = vid.astype(np.int64)
    frame = frame.astype(np.int64)
    lane_label = num["lane_id"].astype(np.int64)

    # Per vehicle, frames must increase in file order; identical duplicates are dropped.
    order = np.lexsort((np.arange(vid.size), vid))  # stable: file order within each vehicle
    v_sorted, f_sorted = vid[order], frame[order]
    same = v_sorted[1:] == v_sorted[:-1]
    step = f_sorted[1:] - f_sorted[:-1]
    bad = np.flatnonzero(same & (step <= 0))
    drop = np.zeros(vid.size, bool)
    if bad.size:
        fields = [c for c in num if c != "vehicle_id"]
        for k in bad:
            i, j = order[k], order[k + 1]
            if step[k] == 0 and all(num[c][i] == num[c][j] for c in fields):
                drop[j] = True
                continue
            what = "repeats" if step[k] == 0 else "comes after"
            raise _fail(
                path,
                int(lines[j]),
                f"frame {frame[j]} of vehicle {vid[j]} {what} its frame {frame[i]} (line {lines[i]}): "
                "frames out of order" + (" or a conflicting duplicate" if step[k] == 0 else ""),
            )
        notes.append(f"dropped {int(drop.sum())} duplicate row(s) (identical vehicle, frame and values)")

    # Lanes of the road.
    if np.any(lane_label[~drop] < 0):
        k = int(np.flatnonzero((lane_label < 0) & ~drop)[0])
        raise _fail(path, int(lines[k]), f"column Lane_ID: {lane_label[k]} is negative")
    main = (lane_label >= 1) & (lane_label <= opts.max_lane_label)
    if opts.extra_lanes:
        main = lane_label >= 1
    off = ~main & ~drop
    if np.any(off):
        labels = sorted(set(lane_label[off].tolist()))
        n_veh = len(set(vid[off].tolist()))
        notes.append(
            f"dropped {int(off.sum())} row(s) of {n_veh} vehicle(s) in lane label(s) "
            f"{', '.join(map(str, labels))} (not lanes 1–{opts.max_lane_label} of the road)"
        )
    keep = main & ~drop
    _, per_frame = np.unique(frame[keep], return_counts=True)
    if per_frame.size and per_frame.max() > MAX_VEHICLES_PER_SCENE:
        raise _fail(
            path,
            None,
            f"{int(per_frame.max())} vehicles in one frame, above the limit of {MAX_VEHICLES_PER_SCENE}",
        )
    if not np.any(keep):
        raise _fail(path, None, f"no rows left in lanes 1–{opts.max_lane_label}")
    n_lanes = opts.n_lanes or int(lane_label[keep].max())
    if int(lane_label[keep].max()) > n_lanes:
        raise _fail(path, None, f"lane label {int(lane_label[keep].max())} on a road of n_lanes={n_lanes}")
    lane_w = opts.lane_width if opts.lane_width is not None else float(units.ft_to_m(NGSIM_LANE_WIDTH))
    road = Road(
        n_lanes=n_lanes, lane_width=lane_w, speed_limit=opts.speed_limit, numbering=LaneNumbering.LEFT_IS_ONE
    )

    have = {c: c in num for c in OPTIONAL}
    x_all = to_m(num["local_y"])
    if have["local_x"]:
        y_all = road.width - to_m(num["local_x"])
    else:
        y_all = None
        notes.append("no Local_X column: lateral position set to the lane centre (lane changes are steps)")
    if not have["v_length"]:
        notes.append(f"no v_Length column: every vehicle assumed {opts.assumed_length} m long")
    if not have["v_width"]:
        notes.append(f"no v_Width column: every vehicle assumed {opts.assumed_width} m wide")
    if not have["v_vel"]:
        notes.append("no v_Vel column: speed from the backward finite difference of Local_Y")
    if not have["v_acc"]:
        notes.append("no v_Acc column: acceleration from the backward finite difference of the speed")
    if have["v_length"] and np.any(num["v_length"][keep] <= 0):
        k = int(np.flatnonzero((num["v_length"] <= 0) & keep)[0])
        raise _fail(path, int(lines[k]), f"column v_Length: {num['v_length'][k]} is not a positive length")
    if have["v_width"] and np.any(num["v_width"][keep] <= 0):
        k = int(np.flatnonzero((num["v_width"] <= 0) & keep)[0])
        raise _fail(path, int(lines[k]), f"column v_Width: {num['v_width'][k]} is not a positive width")

    internal_lane = np.where(keep, n_lanes - np.clip(lane_label, 1, n_lanes), 0)  # LEFT_IS_ONE
    if opts.extra_lanes:
        internal_lane = np.where(keep, n_lanes - lane_label, 0)
    max_gap = max(1, int(round(opts.max_gap_s / opts.frame_dt)))
    next_id = int(vid.max()) + 1
    tracks: list[Track] = []
    n_interp = n_split = 0
    rows_kept = order[keep[order]]
    # group rows of each vehicle (already in frame order)
    vk = vid[rows_kept]
    bounds = np.flatnonzero(np.diff(vk)) + 1
    for grp in np.split(rows_kept, bounds):
        if grp.size == 0:
            continue
        f = frame[grp]
        gaps = np.diff(f)
        cuts = np.flatnonzero(gaps > max_gap) + 1
        for si, seg in enumerate(np.split(grp, cuts)):
            fs = frame[seg]
            full = np.arange(fs[0], fs[-1] + 1)
            if full.size != fs.size:
                n_interp += full.size - fs.size

            def fill(values: np.ndarray, fs=fs, full=full) -> np.ndarray:
                return values if full.size == fs.size else np.interp(full, fs, values)

            x = fill(x_all[seg])
            lane_seg = internal_lane[seg]
            if full.size != fs.size:  # lane of a filled frame: the last recorded one (no look-ahead)
                lane_seg = lane_seg[np.searchsorted(fs, full, side="right") - 1]
            y = fill(y_all[seg]) if y_all is not None else road.lane_center(lane_seg)
            t = full * opts.frame_dt
            if have["v_vel"]:
                v = fill(to_m(num["v_vel"][seg]))
            else:
                v = _backward_diff(x, opts.frame_dt)
            if have["v_acc"]:
                a = fill(to_m(num["v_acc"][seg]))
            else:
                a = _backward_diff(v, opts.frame_dt)
            length = float(np.median(to_m(num["v_length"][seg]))) if have["v_length"] else opts.assumed_length
            width = float(np.median(to_m(num["v_width"][seg]))) if have["v_width"] else opts.assumed_width
            ident = int(vid[seg[0]])
            if si > 0:
                ident = next_id
                next_id += 1
                n_split += 1
            tracks.append(Track(ident, t, x, y, v, a, lane_seg, length, width))
    if opts.lane_extents and tracks:
        road = _lane_extents(road, tracks, opts, notes)
    if n_interp:
        notes.append(f"filled {n_interp} missing frame(s) in gaps ≤ {opts.max_gap_s} s by interpolation")
    if n_split:
        notes.append(f"split {n_split} track(s) at gaps > {opts.max_gap_s} s; later parts got new ids")
    notes.append("lane 1 of the file is the leftmost (NGSIM numbering), converted to internal 0 = rightmost")
    provenance = {
        "format": "NGSIM trajectory CSV",
        "units_in_file": {"ft": "feet, ft/s, ft/s²", "m": "metres, m/s, m/s²"}[unit],
        "frame_dt_s": repr(opts.frame_dt),
        "columns": ",".join(header),
    }
    if location is not None:
        provenance["location"] = location
    tracks.sort(key=lambda tr: tr.vehicle_id)
    source = str(path) if location is None else f"{path}#{location}"
    return TrackSet(road, tuple(tracks), opts.frame_dt, source, provenance, tuple(notes))


def _lane_extents(road: Road, tracks: list[Track], opts: NgsimOptions, notes: list[str]) -> Road:
    """``road`` with the lanes that start or end inside the section and the exits (module docstring)."""
    import dataclasses

    from vehicle_models.scene import Exit

    x_all = np.concatenate([tr.x for tr in tracks])
    lane_all = np.concatenate([tr.lane for tr in tracks])
    lo_all, hi_all = float(x_all.min()), float(x_all.max())
    tol = opts.extent_tolerance
    starts = [-math.inf] * road.n_lanes
    ends = [math.inf] * road.n_lanes
    exits = []
    parts = []
    for lane in range(road.n_lanes):
        xs = x_all[lane_all == lane]
        if xs.size < opts.min_lane_rows:
            continue
        lo, hi = (float(v) for v in np.percentile(xs, [1.0, 99.0]))
        label = road.label_of_lane(lane)
        users = [tr for tr in tracks if np.any(tr.lane == lane)]
        # evidence, not just an edge of the data: most of the lane's vehicles were seen upstream of its
        # start (they moved into it) or drive on downstream of its end (they left it)
        came = sum(1 for tr in users if tr.x.min() < lo - tol)
        left = sum(1 for tr in users if tr.x.max() > hi + tol)
        if lo > lo_all + tol and came >= opts.exit_share * len(users):
            starts[lane] = lo
            parts.append(f"lane {label} starts at x = {lo:.1f} m")
            ending = sum(1 for tr in users if tr.lane[-1] == lane)
            if ending >= opts.exit_share * len(users):
                exits.append(Exit(f"lane {label} exit", hi, (lane,)))
                parts.append(
                    f"lane {label} leads to an exit at x = {hi:.1f} m ({ending}/{len(users)} end in it)"
                )
        if hi < hi_all - tol and left >= opts.exit_share * len(users):
            ends[lane] = hi
            parts.append(f"lane {label} ends at x = {hi:.1f} m ({left}/{len(users)} drive on)")
    changes: dict = {}
    if any(math.isfinite(v) for v in starts):
        changes["lane_starts"] = tuple(starts)
    if any(math.isfinite(v) for v in ends):
        changes["lane_ends"] = tuple(ends)
    if exits:
        changes["exits"] = tuple(exits)
    if not changes:
        return road
    notes.append("lane extents from the recorded positions: " + "; ".join(parts))
    return dataclasses.replace(road, **changes)


def _backward_diff(values: np.ndarray, dt: float) -> np.ndarray:
    """Backward difference (the first sample copies the second's): causal."""
    out = np.empty_like(values, dtype=float)
    if values.size < 2:
        out[:] = 0.0
        return out
    out[1:] = np.diff(values) / dt
    out[0] = out[1]
    return out


def write_ngsim_csv(trackset: TrackSet, path: str | Path, columns: Sequence[str] | None = None) -> Path:
    """Write a track set as an NGSIM CSV in feet (full column set by default).

    For exchange and for tests; ``Lane_ID`` uses NGSIM's numbering (1 = leftmost), ``Local_X`` is
    measured from the left edge. Columns not derivable from tracks (global coordinates, class,
    headways) are written as 0.
    """
    cols = list(columns or NGSIM_COLUMNS)
    road = trackset.road
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for tr in trackset.tracks:
            frames = trackset.frame_of(tr.t)
            for k in range(len(tr)):
                lane = int(tr.lane[k])
                row = {
                    "Vehicle_ID": tr.vehicle_id,
                    "Frame_ID": int(frames[k]),
                    "Total_Frames": len(tr),
                    "Global_Time": int(round(tr.t[k] * 1000)),
                    "Local_X": repr(float(units.m_to_ft(road.width - tr.y[k]))),
                    "Local_Y": repr(float(units.m_to_ft(tr.x[k]))),
                    "v_Length": repr(float(units.m_to_ft(tr.length))),
                    "v_Width": repr(float(units.m_to_ft(tr.width))),
                    "v_Vel": repr(float(units.mps_to_fps(tr.v[k]))),
                    "v_Acc": repr(float(units.mps_to_fps(tr.a[k]))),
                    "Lane_ID": road.n_lanes - lane,
                }
                w.writerow([row.get(c, 0) for c in cols])
    return path
