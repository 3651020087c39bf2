"""Belief over driver levels (seed eqs. 6–8), one per observed vehicle.

Each vehicle has a distribution ``P(k)`` over the levels ``k = 0 … K`` (uniform at first). When a new
scene arrives, the state each level's policy gives the vehicle is compared with its measured state::

    k* = argmin_k  d(ŝ_k(t), s(t))            (eq. 6: the level whose simulated state is closest)
    P(k*) ← P(k*) + δ                          (eq. 7)
    P ← P / Σ P                                (eq. 8)

Choices and their reasons (configurable in :class:`BeliefConfig`):

* **What "simulated state" means** (``mode``). ``"hindsight"`` (default): at the anchor time each
  level's best-response *policy* is kept; at comparison time it is re-simulated from the anchored
  state with the maneuver models, against the other vehicles' motion *as measured* in between. The
  level-k prediction itself assumed the others would play level k−1; when they did not (they rarely
  play exactly that), its car following toward them differs from what happened whatever the
  vehicle's level, and that difference (several tenths of m/s per second) is as large as the
  difference between two levels' choices. Re-simulating against what the others did leaves only the
  vehicle's own choice to explain. ``"anchor"``: compare with the anchored prediction as it was made
  (the literal reading; cheaper, biased as described).
* **Distance** ``d² = (Δx/σx)² + (Δy/σy)² + (Δv/σv)²`` over front-bumper position, lateral centre and
  speed; the scales make a metre longitudinally, a decimetre laterally and 0.2 m/s comparable (the
  lateral coordinate tells a lane change from keep; speed tells accelerate from decelerate). Noisy
  real data wants larger scales (calibrate them on it).
* **When to compare.** 50 ms after a prediction every level predicts nearly the same state (a lane
  change has moved 1 mm sideways), so comparing every cycle would feed measurement noise into the
  belief. A vehicle's policies are kept as an *anchor* and compared with the first scene at least
  ``update_interval`` (default 1 s = one decision interval) later; then a new anchor is taken.
  Anchors older than ``max_anchor_age`` are dropped.
* **Agreement.** The update is skipped when all levels' simulated states lie within ``agree_tol`` (in
  units of ``d``) of each other: the measurement cannot tell them apart (the seed; Tian et al.).
* **Ties.** When several levels are within ``agree_tol`` of the best distance, δ is shared among them
  in proportion to their current beliefs: the measurement speaks against the others but not for one
  of the tied levels over another, so their ratio is kept (an equal split would pull a well-supported
  level back toward a tied one at every such update).
* **Floor.** After renormalising, ``P ← floor + (1 − (K+1)·floor)·P`` so no level ever reaches 0 and a
  driver who changes style can be recognised again. Repeated evidence for one level saturates its
  belief at ``(1 − floor)/(1 + 3·floor)`` for δ = 1 and three levels (0.92 with the defaults).
* **Initial belief** ``prior`` (default uniform): what is assumed of a vehicle never seen before.
* ``δ = 1`` (an update moves half the remaining mass to k*: ``P(k*) ← (P(k*) + 1)/2``; Tian's
  β = 0.6 at 4 Hz is similar per second); vehicles unseen for ``forget_after`` seconds are forgotten
  (bounded memory on long replays).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from vehicle_models.config import require
from vehicle_models.maneuvers import (
    CarFollowingParams,
    KernelModelArgs,
    ManeuverParams,
    OtherTracks,
    rollout_kernel,
)
from vehicle_models.scene import Road, Scene

__all__ = [
    "BeliefConfig",
    "BeliefMode",
    "BeliefTracker",
    "BeliefUpdate",
    "level_distances",
    "level_spread",
    "update_belief",
    "update_beliefs",
]


class BeliefMode(StrEnum):
    """What a level's "simulated state" is compared as (module docstring)."""

    HINDSIGHT = "hindsight"
    ANCHOR = "anchor"


@dataclass(frozen=True)
class BeliefConfig:
    """Parameters of the belief update (module docstring)."""

    mode: BeliefMode = BeliefMode.HINDSIGHT
    delta: float = 1.0  # δ of eq. 7
    floor: float = 0.02  # minimum probability of any level
    update_interval: float = 1.0  # s between an anchor and the scene it is compared with
    max_anchor_age: float = 5.0  # s; older anchors are dropped (≤ the prediction horizon)
    agree_tol: float = 0.5  # in units of the distance d
    sigma_x: float = 1.0  # m
    sigma_y: float = 0.1  # m
    sigma_v: float = 0.2  # m/s
    forget_after: float = 10.0  # s
    prior: tuple[float, ...] = ()  # initial P(k), one per level (normalised); empty: uniform

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", BeliefMode(self.mode))
        prior = tuple(float(p) for p in self.prior)
        require(
            all(math.isfinite(p) and p > 0 for p in prior),
            "BeliefConfig",
            "prior",
            f"positive finite weights, one per level, got {list(self.prior)}",
        )
        object.__setattr__(self, "prior", prior)
        for name in ("delta", "update_interval", "max_anchor_age", "sigma_x", "sigma_y", "sigma_v"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "BeliefConfig", name, f"positive, got {value}")
        require(math.isfinite(self.floor) and 0 <= self.floor < 0.2, "BeliefConfig", "floor", "in [0, 0.2)")
        require(math.isfinite(self.agree_tol) and self.agree_tol >= 0, "BeliefConfig", "agree_tol", "≥ 0")
        require(
            math.isfinite(self.forget_after) and self.forget_after > 0,
            "BeliefConfig",
            "forget_after",
            "positive",
        )
        require(
            self.max_anchor_age >= self.update_interval,
            "BeliefConfig",
            "max_anchor_age",
            f"at least update_interval ({self.update_interval} s)",
        )

    @property
    def scale(self) -> np.ndarray:
        return np.array([self.sigma_x, self.sigma_y, self.sigma_v])


def level_distances(predicted: np.ndarray, measured: np.ndarray, config: BeliefConfig) -> np.ndarray:
    """Normalised distances ``d_k`` (eq. 6) of ``(..., L, 3)`` predicted ``(x, y, v)`` to ``(..., 3)``
    measured states: ``(..., L)``."""
    diff = (
        np.asarray(predicted, dtype=float) - np.asarray(measured, dtype=float)[..., None, :]
    ) / config.scale
    return np.sqrt(np.sum(diff * diff, axis=-1))


def level_spread(predicted: np.ndarray, config: BeliefConfig) -> np.ndarray:
    """Largest normalised distance between two levels' states ``(..., L, 3)``: ``(...)``."""
    p = np.asarray(predicted, dtype=float) / config.scale
    diff = p[..., :, None, :] - p[..., None, :, :]
    return np.sqrt(np.max(np.sum(diff * diff, axis=-1), axis=(-2, -1)))


def update_beliefs(
    p: np.ndarray, distances: np.ndarray, spread: np.ndarray, config: BeliefConfig
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`update_belief` for ``n`` vehicles at once: ``p``, ``distances`` ``(n, L)``, ``spread``
    ``(n,)``. Returns the new ``(n, L)`` beliefs and the ``(n, L)`` bool mask of credited levels."""
    p = np.asarray(p, dtype=float)
    d = np.asarray(distances, dtype=float)
    spread = np.asarray(spread, dtype=float)
    if p.ndim != 2 or p.shape != d.shape or spread.shape != p.shape[:1]:
        raise ValueError(f"update_beliefs: shapes {p.shape}, {d.shape}, {spread.shape} do not match")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(spread))):
        raise ValueError("update_belief: distances must be finite")
    winners = (d <= d.min(axis=1, keepdims=True) + config.agree_tol) & (spread > config.agree_tol)[:, None]
    mass = np.where(winners, p, 0.0)
    total = mass.sum(axis=1, keepdims=True)
    n_win = winners.sum(axis=1, keepdims=True)
    share = np.where(total > 0, mass / np.where(total > 0, total, 1.0), winners / np.maximum(n_win, 1))
    new = p + config.delta * share
    new /= new.sum(axis=1, keepdims=True)
    new = config.floor + (1.0 - p.shape[1] * config.floor) * new
    skipped = ~winners.any(axis=1)
    new[skipped] = p[skipped]
    return new, winners


def update_belief(
    p: np.ndarray, distances: np.ndarray, spread: float, config: BeliefConfig
) -> tuple[np.ndarray, tuple[int, ...]]:
    """One belief update (eqs. 6–8). Returns the new ``P`` and the levels credited (empty: skipped).

    ``p``: ``(L,)`` current belief; ``distances``: ``(L,)`` from :func:`level_distances`; ``spread``:
    :func:`level_spread` of the levels' simulated states.
    """
    p = np.asarray(p, dtype=float)
    d = np.asarray(distances, dtype=float)
    if p.shape != d.shape or p.ndim != 1:
        raise ValueError(f"update_belief: belief {p.shape} and distances {d.shape} must be (L,)")
    if not (np.all(np.isfinite(d)) and math.isfinite(spread)):
        raise ValueError("update_belief: distances must be finite")
    new, winners = update_beliefs(p[None, :], d[None, :], np.array([spread]), config)
    return new[0], tuple(int(k) for k in np.flatnonzero(winners[0]))


@dataclass(frozen=True)
class Anchor:
    """What is kept of one vehicle's levels at an anchor time (see :meth:`BeliefTracker.anchor`).

    ``state``: ``(x, y, v, v_des, length, lc_tau0, lc_from, lc_to, a0)`` at the anchor (SI; NaN lane
    change = none; ``a0`` the measured acceleration the rollouts start from). ``decisions``:
    ``(L, D)`` maneuver codes of each level's best response. ``t``: ``(T+1,)`` absolute times and
    ``states``: ``(L, 3, T+1)`` each level's predicted ``x, y, v`` (used in ``"anchor"`` mode).
    """

    time: float
    state: np.ndarray
    decisions: np.ndarray
    t: np.ndarray
    states: np.ndarray


@dataclass(frozen=True)
class BeliefUpdate:
    """What happened to one vehicle's belief at one scene."""

    vehicle_id: int
    time: float
    levels_credited: tuple[int, ...]  # empty when skipped (all levels agreed)
    distances: tuple[float, ...]
    belief: tuple[float, ...]


@dataclass
class BeliefTracker:
    """The beliefs of all observed vehicles, the anchors they are updated from, and (for
    ``"hindsight"``) the recent measured motion of every vehicle.

    Call :meth:`observe` with each new scene *before* predicting from it (it updates the beliefs
    whose anchors are old enough), then :meth:`anchor` with the levels computed from that scene.
    ``car_following``, ``maneuver``, ``dt`` and ``decision_dt`` are the dynamics the levels were
    computed with (the hindsight re-simulation must use the same).
    """

    n_levels: int
    config: BeliefConfig = field(default_factory=BeliefConfig)
    car_following: CarFollowingParams = field(default_factory=CarFollowingParams)
    maneuver: ManeuverParams = field(default_factory=ManeuverParams)
    dt: float = 0.05
    decision_dt: float = 1.0
    _belief: dict[int, np.ndarray] = field(default_factory=dict, init=False, repr=False)
    _anchor: dict[int, Anchor] = field(default_factory=dict, init=False, repr=False)
    _seen: dict[int, float] = field(default_factory=dict, init=False, repr=False)
    # measured history: (time, {id: (x, y, v, length)})
    _history: list[tuple[float, dict[int, tuple[float, float, float, float]]]] = field(
        default_factory=list, init=False, repr=False
    )

    def __post_init__(self) -> None:
        require(1 <= self.n_levels <= 10, "BeliefTracker", "n_levels", "in [1, 10]")
        require(
            not self.config.prior or len(self.config.prior) == self.n_levels,
            "BeliefConfig",
            "prior",
            f"{self.n_levels} weights (one per level 0…{self.n_levels - 1}), got {len(self.config.prior)}",
        )

    def reset(self) -> None:
        """Forget every belief, anchor and measured history."""
        self._belief.clear()
        self._anchor.clear()
        self._seen.clear()
        self._history.clear()

    @property
    def prior(self) -> np.ndarray:
        """The initial belief: ``config.prior`` normalised, or uniform."""
        if self.config.prior:
            p = np.asarray(self.config.prior, dtype=float)
            return p / p.sum()
        return np.full(self.n_levels, 1.0 / self.n_levels)

    def belief(self, vehicle_id: int) -> np.ndarray:
        """``(L,)`` P(level) of a vehicle (the uniform prior for one never updated)."""
        p = self._belief.get(vehicle_id)
        return self.prior if p is None else p.copy()

    def beliefs(self) -> dict[int, np.ndarray]:
        """Copies of all beliefs held."""
        return {vid: p.copy() for vid, p in self._belief.items()}

    def needs_anchor(self, vehicle_id: int) -> bool:
        return vehicle_id not in self._anchor

    # --- per scene --------------------------------------------------------------------------------
    def observe(self, scene: Scene) -> list[BeliefUpdate]:
        """Update beliefs from ``scene`` (measured states) against the anchors old enough."""
        cfg = self.config
        now = float(scene.time)
        if self._history and now < self._history[-1][0] - 1e-9:
            # time went backwards: a new replay; what was anchored no longer applies
            self._anchor.clear()
            self._history.clear()
        if self._history and abs(now - self._history[-1][0]) < 1e-9:
            self._history.pop()  # the same instant again: keep the newer measurement
        self._history.append((now, {v.id: (v.x, v.y, v.v, v.length) for v in scene.vehicles}))
        oldest = min((a.time for a in self._anchor.values()), default=now)
        while len(self._history) > 1 and self._history[1][0] <= min(oldest, now - cfg.max_anchor_age):
            self._history.pop(0)
        due: list[tuple[int, Anchor, np.ndarray]] = []
        for veh in scene.vehicles:
            self._seen[veh.id] = now
            anchor = self._anchor.get(veh.id)
            if anchor is None:
                continue
            age = now - anchor.time
            if age > cfg.max_anchor_age or now > anchor.t[-1] + 1e-9:
                del self._anchor[veh.id]  # its prediction has run out
                continue
            if age < cfg.update_interval - 1e-9:
                continue
            due.append((veh.id, anchor, np.array([veh.x, veh.y, veh.v])))
        updates: list[BeliefUpdate] = []
        if due:
            simulated = self._simulate(due, now, scene.road)  # (n_due, L, 3)
            measured = np.stack([m for _, _, m in due])
            dist = level_distances(simulated, measured, cfg)
            spread = level_spread(simulated, cfg)
            prior = self.prior
            p_old = np.stack([self._belief.get(vid, prior) for vid, _, _ in due])
            p_new, credited = update_beliefs(p_old, dist, spread, cfg)
            levels = np.arange(self.n_levels)
            for n, (vid, _, _) in enumerate(due):
                self._belief[vid] = p_new[n]
                del self._anchor[vid]
                updates.append(
                    BeliefUpdate(
                        vid,
                        now,
                        tuple(levels[credited[n]].tolist()),
                        tuple(dist[n].tolist()),
                        tuple(p_new[n].tolist()),
                    )
                )
        stale = [vid for vid, t in self._seen.items() if now - t > cfg.forget_after or t > now + 1e-9]
        for vid in stale:
            self._seen.pop(vid, None)
            self._belief.pop(vid, None)
            self._anchor.pop(vid, None)
        return updates

    def anchor(
        self,
        vehicle_id: int,
        time: float,
        state: np.ndarray,
        decisions: np.ndarray,
        t: np.ndarray,
        states: np.ndarray,
    ) -> None:
        """Keep a vehicle's levels computed from the scene at ``time`` (see :class:`Anchor`), unless
        it already has an anchor (the older one stays until it is compared)."""
        if vehicle_id in self._anchor:
            return
        states = np.asarray(states, dtype=float)
        decisions = np.asarray(decisions, dtype=np.int64)
        if states.shape[:2] != (self.n_levels, 3) or decisions.shape[0] != self.n_levels:
            raise ValueError(f"BeliefTracker.anchor: expected {self.n_levels} levels")
        self._anchor[vehicle_id] = Anchor(
            float(time), np.asarray(state, dtype=float), decisions, np.asarray(t, dtype=float), states
        )

    # --- simulation of the levels -----------------------------------------------------------------
    def _simulate(self, due: list[tuple[int, Anchor, np.ndarray]], now: float, road: Road) -> np.ndarray:
        """``(n_due, L, 3)``: each due vehicle's levels' ``x, y, v`` at ``now``."""
        out = np.empty((len(due), self.n_levels, 3))
        if self.config.mode is BeliefMode.ANCHOR:
            for n, (_, anchor, _) in enumerate(due):
                out[n] = _interp_states(anchor.t, anchor.states, now)
            return out
        # group by anchor time (usually one group: the anchors are taken in the same cycle)
        groups: dict[float, list[int]] = {}
        for n, (_, anchor, _) in enumerate(due):
            groups.setdefault(anchor.time, []).append(n)
        for t_a, members in groups.items():
            out[members] = self._hindsight(t_a, [due[n] for n in members], now, road)
        return out

    def _hindsight(
        self, t_a: float, due: list[tuple[int, Anchor, np.ndarray]], now: float, road: Road
    ) -> np.ndarray:
        """Re-simulate each due vehicle's levels' decisions from its anchored state against the
        others' measured motion since ``t_a`` (interpolated onto the rollout grid)."""
        L = self.n_levels
        n_steps = max(1, math.ceil((now - t_a) / self.dt - 1e-9))
        grid = t_a + np.arange(n_steps + 1) * self.dt
        hist = [(t, d) for t, d in self._history if t >= t_a - 1e-9]
        ids = sorted(set.intersection(*(set(d) for _, d in hist))) if hist else []
        others = None
        own_col = {vid: j for j, vid in enumerate(ids)}
        if ids:
            times = np.array([t for t, _ in hist])
            vals = np.array([[d[vid] for vid in ids] for _, d in hist])  # (H, M, 4)
            tracks = _interp_tracks(times, vals[:, :, :3], grid)  # (3, M, n+1)
            lane_width = road.lane_width
            others = OtherTracks(
                x=tracks[0],
                lane=np.floor(tracks[1] / lane_width).astype(np.int64),
                v=tracks[2],
                length=vals[0, :, 3],
            )
        n_c = len(due) * L
        state = np.repeat(np.stack([_state9(a.state) for _, a, _ in due]), L, axis=0)  # (n_c, 9)
        decisions = np.concatenate([a.decisions for _, a, _ in due])
        exclude = None
        if others is not None:
            exclude = np.zeros((n_c, others.n), dtype=bool)
            for n, (vid, _, _) in enumerate(due):
                if vid in own_col:
                    exclude[n * L : (n + 1) * L, own_col[vid]] = True
        if others is None:
            others = OtherTracks(
                x=np.zeros((0, n_steps + 1)),
                lane=np.zeros((0, n_steps + 1), dtype=np.int64),
                v=np.zeros((0, n_steps + 1)),
                length=np.zeros(0),
            )
            exclude = np.zeros((n_c, 0), dtype=bool)
        # the compiled kernel of vehicle_models.maneuvers.rollout, called directly: the wrapper's
        # checks and conversions cost more than this small rollout (every array here is built above)
        cf, mp = self.car_following, self.maneuver
        out = np.empty((5, n_c, n_steps + 1))
        lanes = np.empty((n_c, n_steps + 1), dtype=np.int64)
        zeros = np.zeros(n_c, dtype=np.int64)
        st = np.ascontiguousarray(state.T)  # (9, n_c)
        steps_per_dec = int(round(self.decision_dt / self.dt))
        a_w0, a_decay = mp.accel_blend(float(self.dt))
        rollout_kernel(
            st[0], st[1], st[2], st[3], st[4], np.ascontiguousarray(decisions), steps_per_dec,
            np.ascontiguousarray(others.x), np.ascontiguousarray(others.lane), np.ascontiguousarray(others.v),
            np.ascontiguousarray(others.length, dtype=float), exclude, False,
            *KernelModelArgs.of(cf, mp, road.lane_width), float(self.dt), int(n_steps), out[0], out[1],
            out[2], out[3], out[4], lanes, st[5], st[6], st[7], zeros, zeros, np.ascontiguousarray(st[8]),
            a_w0, a_decay, bool(mp.chain_lane_changes),
        )  # fmt: skip
        w = min(max((now - grid[-2]) / self.dt, 0.0), 1.0)
        sim = (1.0 - w) * out[:3, :, -2] + w * out[:3, :, -1]  # (3, n_c)
        return sim.T.reshape(len(due), L, 3)


def _state9(state: np.ndarray) -> np.ndarray:
    """An anchored state with its measured acceleration (states anchored without one start at 0)."""
    state = np.asarray(state, dtype=float)
    return state if state.size >= 9 else np.concatenate([state, np.zeros(9 - state.size)])


def _interp_states(t: np.ndarray, states: np.ndarray, now: float) -> np.ndarray:
    """``(L, 3)``: ``states`` ``(L, 3, T+1)`` sampled at times ``t`` interpolated at ``now``."""
    i1 = int(min(max(np.searchsorted(t, now), 1), t.size - 1))
    w = (now - t[i1 - 1]) / (t[i1] - t[i1 - 1])
    return (1.0 - w) * states[:, :, i1 - 1] + w * states[:, :, i1]


def _interp_tracks(times: np.ndarray, vals: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``vals`` ``(H, M, 3)`` at ``times`` onto ``grid``: ``(3, M, G)``.
    Before the first / after the last sample the track is extrapolated at its measured speed (x)
    and held (y, v)."""
    if times.size == 1:
        x = vals[0, :, 0][:, None] + vals[0, :, 2][:, None] * (grid[None, :] - times[0])
        return np.stack(
            [
                x,
                np.repeat(vals[0, :, 1][:, None], grid.size, 1),
                np.repeat(vals[0, :, 2][:, None], grid.size, 1),
            ]
        )
    idx = np.clip(np.searchsorted(times, grid), 1, times.size - 1)
    t0, t1 = times[idx - 1], times[idx]
    w = np.clip((grid - t0) / (t1 - t0), 0.0, 1.0)
    v0, v1 = vals[idx - 1], vals[idx]  # (G, M, 3)
    out = (1.0 - w)[:, None, None] * v0 + w[:, None, None] * v1
    after = grid > times[-1]
    if np.any(after):
        out[after, :, 0] = vals[-1, :, 0] + vals[-1, :, 2] * (grid[after, None] - times[-1])
    return out.transpose(2, 1, 0)
