"""A solved game: :class:`LevelKSolution` (every vehicle's candidates at every level), the
:class:`Policy` a level-k driver plays, and the targets' maneuver sequences (:class:`SequenceCodes`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from prediction.levelk.config import N_MANEUVERS, LevelKConfig
from prediction.levelk.kernels.targets import sequence_kernel, targets_kernel
from prediction.levelk.policies import PolicySet
from vehicle_models.maneuvers import MANEUVER_LABELS, LaneChangeState
from vehicle_models.roles import (
    OCCUPANCY_OVERLAP,
    Hypothesis,
    TargetPrediction,
    Trajectory,
    trusted_hypothesis,
    trusted_target_prediction,
    trusted_trajectory,
)
from vehicle_models.scene import Scene

__all__ = ["LevelKSolution", "Policy", "SequenceCodes", "group_sequences"]


@dataclass(frozen=True, eq=False)
class Policy:
    """A vehicle's policy at one level: what a level-k driver plays.

    ``decisions``: maneuver labels, one per decision interval of ``decision_dt`` s starting at the
    scene's time (execute the first, re-plan at the next interval). ``maneuver``: the label the
    prediction gives it (lateral outcome first). ``value``: its horizon value (eq. 2).
    ``trajectory``: its rollout against the others at the level below.
    """

    vehicle_id: int
    level: int
    decisions: tuple[str, ...]
    decision_dt: float
    maneuver: str
    value: float
    trajectory: Trajectory

    @property
    def first(self) -> str:
        """The maneuver to execute now."""
        return self.decisions[0]


@dataclass(frozen=True, eq=False)
class LevelKSolution:
    """The game solved on one scene: every vehicle's candidates at every level.

    Arrays (``L = K+1`` levels, ``C`` candidates of all vehicles, ``T+1`` times): ``x, y, v, vy, a``
    and ``lane`` are ``(L, C, T+1)`` rollouts; ``values``, ``probabilities`` (quantal, per vehicle and
    level they sum to 1) and ``labels`` (maneuver codes) are ``(L, C)``; ``maneuver_probabilities`` is
    ``(L, m, 5)``; ``best`` ``(L, m)`` the arg-max candidate of each vehicle per level. ``owner``
    ``(C,)`` is the vehicle row of each candidate, ``policy`` ``(C,)`` its row in ``policies``.
    """

    scene: Scene
    config: LevelKConfig
    policies: PolicySet
    owner: np.ndarray
    policy: np.ndarray
    first: np.ndarray  # (m+1,) candidates of vehicle row i are first[i]:first[i+1]
    t: np.ndarray  # (T+1,) absolute times
    x: np.ndarray
    y: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    values: np.ndarray
    probabilities: np.ndarray
    labels: np.ndarray
    maneuver_probabilities: np.ndarray
    best: np.ndarray
    keep_x: np.ndarray  # (m, T+1) the "no action" tracks
    keep_y: np.ndarray
    keep_v: np.ndarray
    v_des: np.ndarray  # (m,) desired speeds used, m/s
    lane_change: LaneChangeState  # (m,) lane changes in progress at the start

    @property
    def ids(self) -> tuple[int, ...]:
        return self.scene.ids

    def row(self, vehicle_id: int) -> int:
        if vehicle_id not in self.scene:
            raise ValueError(f"vehicle {vehicle_id} is not in the solved scene (ids {list(self.scene.ids)})")
        return self.scene.index_of(vehicle_id)

    def _check_level(self, level: int) -> None:
        if not (0 <= level < self.best.shape[0]):
            raise ValueError(f"level {level} was not computed (levels 0…{self.best.shape[0] - 1})")

    def trajectory(self, level: int, candidate: int) -> Trajectory:
        """Rollout of one candidate at one level (absolute times)."""
        # copies: the rollouts live in a workspace the next game reuses (``t`` is this solution's own)
        return trusted_trajectory(
            self.t,
            self.x[level, candidate].copy(),
            self.y[level, candidate].copy(),
            self.v[level, candidate].copy(),
            self.lane[level, candidate].copy(),
        )

    def policy_of(self, vehicle_id: int, level: int) -> Policy:
        """The level-``level`` best response of ``vehicle_id``."""
        self._check_level(level)
        c = int(self.best[level, self.row(vehicle_id)])
        return Policy(
            vehicle_id=int(vehicle_id),
            level=int(level),
            decisions=self.policies.labels(int(self.policy[c])),
            decision_dt=self.policies.decision_dt,
            maneuver=MANEUVER_LABELS[int(self.labels[level, c])],
            value=float(self.values[level, c]),
            trajectory=self.trajectory(level, c),
        )

    def level_states(self, vehicle_id: int) -> np.ndarray:
        """``(L, 3, T+1)`` predicted ``x, y, v`` of each level's best response (for the beliefs)."""
        i = self.row(vehicle_id)
        c = self.best[:, i]
        lv = np.arange(c.size)
        return np.stack([self.x[lv, c], self.y[lv, c], self.v[lv, c]], axis=1)

    def maneuver_distribution(self, vehicle_id: int, belief: np.ndarray | None = None) -> dict[str, float]:
        """Eqs. 3–4: ``Σ_k P(k)·p^k(maneuver)`` (uniform ``P`` when ``belief`` is None)."""
        p = self._belief(belief)
        probs = p @ self.maneuver_probabilities[:, self.row(vehicle_id), :]
        probs = np.maximum(probs, 0.0)
        probs /= probs.sum()
        return {label: float(probs[j]) for j, label in enumerate(MANEUVER_LABELS)}

    def _belief(self, belief: np.ndarray | None) -> np.ndarray:
        n = self.best.shape[0]
        if belief is None:
            return np.full(n, 1.0 / n)
        p = np.asarray(belief, dtype=float).reshape(-1)
        vals = p.tolist()  # a few numbers: checked in Python (four NumPy calls cost more)
        valid = all(math.isfinite(x) and x >= 0 for x in vals) and any(x > 0 for x in vals)
        if len(vals) != n or not valid:
            raise ValueError(f"belief must be {n} non-negative finite numbers, got {belief!r}")
        return p / p.sum()

    def target_prediction(self, vehicle_id: int, belief: np.ndarray | None = None) -> TargetPrediction:
        """The :class:`~vehicle_models.roles.TargetPrediction` of one vehicle (eqs. 3–4, hypotheses)."""
        return self.target_predictions([vehicle_id], [belief])[vehicle_id]

    def candidate_tokens(self, candidates: np.ndarray) -> np.ndarray:
        """``(L, len(candidates), D)`` the maneuver-sequence tokens of candidates' rollouts at every
        level: per decision interval (``D`` of them over the horizon), ``left``/``right`` where the lane
        index changes in it, else ``accelerate``/``decelerate``/``keep`` by its speed change against
        ``± sequence_accel_threshold · decision_dt`` — the tokens
        :func:`prediction.data.labels.sequence_tokens` reads from recorded tracks."""
        cfg = self.config
        spd = int(round(cfg.policies.decision_dt / cfg.dt))
        n_dec = cfg.n_steps // spd
        cand = np.asarray(candidates, dtype=np.int64)
        lane = self.lane[:, cand, : n_dec * spd + 1]
        v = self.v[:, cand, : n_dec * spd + 1]
        change = np.diff(lane, axis=-1).reshape(lane.shape[0], cand.size, n_dec, spd)
        moved = change != 0
        first = np.take_along_axis(change, np.argmax(moved, axis=-1)[..., None], axis=-1)[..., 0]
        thr = cfg.sequence_accel_threshold * cfg.policies.decision_dt
        dv = v[..., spd::spd] - v[..., : n_dec * spd : spd]
        tok = np.where(dv >= thr, 1, np.where(dv <= -thr, 2, 0))
        tok = np.where(moved.any(axis=-1), np.where(first > 0, 3, 4), tok)
        return tok.astype(np.int64)

    def sequence_distribution(
        self, vehicle_id: int, belief: np.ndarray | None = None, n_intervals: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The predicted maneuver sequences of one vehicle over its first ``n_intervals`` decision
        intervals (default: the whole horizon): ``(S, n)`` distinct token sequences (codes of
        :data:`~vehicle_models.maneuvers.MANEUVER_LABELS`) and their ``(S,)`` probabilities (eqs. 3–4:
        ``Σ_k P(k)·π^k`` of the candidates whose rollout does that), most probable first."""
        i = self.row(vehicle_id)
        p = self._belief(belief)
        cand = np.arange(self.first[i], self.first[i + 1])
        tok = self.candidate_tokens(cand)
        if n_intervals is not None:
            tok = tok[..., : int(n_intervals)]
        w = p[:, None] * self.probabilities[:, cand]  # (L, nc)
        return group_sequences(tok.reshape(-1, tok.shape[-1]), w.reshape(-1))

    def target_predictions(
        self,
        vehicle_ids: Sequence[int],
        beliefs: Sequence[np.ndarray | None] | None = None,
        sequences: dict[int, SequenceCodes] | None = None,
    ) -> dict[int, TargetPrediction]:
        """:meth:`target_prediction` of several vehicles at once (one pass of array operations).

        ``beliefs``: one P(level) per vehicle (``None``: uniform); default all uniform. Each target's
        ``sequence`` is its most probable maneuver sequence over the horizon (one token per decision
        interval, :meth:`sequence_distribution`); ``sequences``, when given, receives every target's
        whole sequence distribution (id → :class:`SequenceCodes`; ``decode()`` gives ``(S, D)`` codes
        and ``(S,)`` probabilities).
        """
        cfg = self.config
        ids = [int(v) for v in vehicle_ids]
        if not ids:
            return {}
        rows = np.array([self.row(v) for v in ids])
        beliefs = [None] * len(ids) if beliefs is None else list(beliefs)
        if len(beliefs) != len(ids):
            raise ValueError(f"target_predictions: {len(beliefs)} beliefs for {len(ids)} vehicles")
        p_level = np.stack([self._belief(b) for b in beliefs])  # (n, L)
        n, L = p_level.shape
        H = cfg.max_hypotheses
        nt = self.t.size
        probs = np.empty((n, N_MANEUVERS))
        h_label = np.empty((n, H), dtype=np.int64)
        seq_cand = np.empty(n, dtype=np.int64)
        hx, hy, hv = np.empty((n, H, nt)), np.empty((n, H, nt)), np.empty((n, H, nt))
        hlane = np.empty((n, H, nt), dtype=np.int64)
        hocc = np.zeros((n, H, nt), dtype=np.bool_)
        vehicles = [self.scene.vehicles[r] for r in rows.tolist()]
        widths = np.array([v.width for v in vehicles])
        if self.scene.ego_id is not None:
            ego_lane = self.scene.ego.lane
            lo, hi = ego_lane * self.scene.road.lane_width, (ego_lane + 1) * self.scene.road.lane_width
        else:
            lo, hi = np.nan, np.nan  # no ego: never in its lane
        targets_kernel(
            p_level, rows, self.first, self.probabilities, self.labels, self.maneuver_probabilities,
            self.x, self.y, self.v, self.lane, widths, float(lo), float(hi), OCCUPANCY_OVERLAP,
            float(cfg.min_hypothesis_probability), probs, h_label, seq_cand, hx, hy, hv, hlane, hocc,
        )  # fmt: skip
        # maneuver sequences: every target's candidates' token sequences (as base-5 codes) and weights,
        # the most probable one, in one compiled pass
        spd = int(round(cfg.policies.decision_dt / cfg.dt))
        n_dec = cfg.n_steps // spd
        width = L * int((self.first[rows + 1] - self.first[rows]).max())
        seq_code = np.empty((n, width), dtype=np.int64)
        seq_w = np.empty((n, width))
        seq_n = np.empty(n, dtype=np.int64)
        seq_best = np.empty(n, dtype=np.int64)
        sequence_kernel(rows, self.first, p_level, self.probabilities, self.lane, self.v, spd, n_dec,
                         cfg.sequence_accel_threshold * cfg.policies.decision_dt, seq_code, seq_w, seq_n,
                         seq_best)  # fmt: skip
        digits = N_MANEUVERS ** np.arange(n_dec)
        out: dict[int, TargetPrediction] = {}
        levels = list(range(L))
        probs_l = probs.tolist()
        labels_l = h_label.tolist()
        # the game's rollouts are finite by construction; one check for the batch, and the validating
        # constructors (which say what is wrong) if it ever fails
        trusted = bool(np.isfinite(hx).all() and np.isfinite(hy).all() and np.isfinite(hv).all())
        make_hyp = trusted_hypothesis if trusted else Hypothesis
        make_tp = trusted_target_prediction if trusted else TargetPrediction
        t_grid = self.t
        for t, vid in enumerate(ids):
            veh = vehicles[t]
            hyps = []
            for h, j in enumerate(labels_l[t]):
                if j < 0:
                    break
                if trusted:
                    traj = trusted_trajectory(t_grid, hx[t, h], hy[t, h], hv[t, h], hlane[t, h])
                else:
                    traj = Trajectory(t=t_grid, x=hx[t, h], y=hy[t, h], v=hv[t, h], lane=hlane[t, h])
                hyps.append(
                    make_hyp(vid, probs_l[t][j], traj, veh.length, veh.width, MANEUVER_LABELS[j], hocc[t, h])
                )
            k = int(seq_n[t])
            if sequences is not None:
                sequences[vid] = SequenceCodes(seq_code[t, :k].copy(), seq_w[t, :k].copy(), n_dec)
            best = (int(seq_best[t]) // digits) % N_MANEUVERS
            out[vid] = make_tp(
                vid,
                dict(zip(MANEUVER_LABELS, probs_l[t], strict=True)),
                tuple(hyps),
                tuple(MANEUVER_LABELS[c] for c in best.tolist()),
                dict(zip(levels, p_level[t].tolist(), strict=True)),
            )
        return out

    def anchors(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`anchor_of` of every vehicle: ``(m, 9)`` states and ``(m, L, D)`` decisions."""
        arr = self.scene.arrays()
        lc = self.lane_change
        a0 = np.clip(arr.a, -self.config.car_following.max_decel, self.config.car_following.max_accel)
        states = np.stack(
            [arr.x, arr.y, arr.v, self.v_des, arr.length, lc.tau0, lc.y_from, lc.y_to, a0], axis=1
        )
        decisions = self.policies.decisions[self.policy[self.best.T]]  # (m, L, D)
        return states, decisions

    def anchor_of(self, vehicle_id: int) -> tuple[np.ndarray, np.ndarray]:
        """What the beliefs keep of a vehicle's levels: its state ``(x, y, v, v_des, length, lc_tau0,
        lc_from, lc_to, a0)`` and ``(L, D)`` decisions of each level's best response."""
        i = self.row(vehicle_id)
        veh = self.scene.vehicles[i]
        lc = self.lane_change
        cf = self.config.car_following
        state = np.array(
            [veh.x, veh.y, veh.v, self.v_des[i], veh.length, lc.tau0[i], lc.y_from[i], lc.y_to[i],
             min(max(veh.a, -cf.max_decel), cf.max_accel)]
        )  # fmt: skip
        return state, self.policies.decisions[self.policy[self.best[:, i]]]

    def all_level_states(self) -> np.ndarray:
        """``(m, L, 3, T+1)`` :meth:`level_states` of every vehicle (a fresh array)."""
        lv = np.arange(self.best.shape[0])[:, None]
        b = self.best
        return np.stack([self.x[lv, b], self.y[lv, b], self.v[lv, b]], axis=2).transpose(1, 0, 2, 3)


@dataclass(frozen=True, eq=False)
class SequenceCodes:
    """One target's candidates' sequence codes (base 5, ``digits`` intervals) and their weights, as the
    compiled pass left them; :meth:`decode` groups them into the distribution."""

    codes: np.ndarray
    weights: np.ndarray
    digits: int

    def decode(self) -> tuple[np.ndarray, np.ndarray]:
        tokens = (self.codes[:, None] // (N_MANEUVERS ** np.arange(self.digits))[None, :]) % N_MANEUVERS
        return group_sequences(tokens, self.weights)


def group_sequences(tokens: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of ``tokens`` ``(N, D)`` with their summed ``weights`` (normalised), most
    probable first (ties: the smaller code first, so the result is deterministic)."""
    d = tokens.shape[1]
    code = tokens @ (N_MANEUVERS ** np.arange(d))
    uniq, inv = np.unique(code, return_inverse=True)
    total = np.bincount(inv.reshape(-1), weights=weights, minlength=uniq.size)
    s = total.sum()
    total = total / s if s > 0 else np.full(uniq.size, 1.0 / uniq.size)
    order = np.lexsort((uniq, -total))
    seqs = (uniq[order, None] // (N_MANEUVERS ** np.arange(d))[None, :]) % N_MANEUVERS
    return seqs.astype(np.int64), total[order]
