r"""Baseline controllers and the controller factory.

``cth`` — a production-like constant-time-gap ACC, the fuel baseline
--------------------------------------------------------------------
A baseline is only as strong as the user's alternative, so ``cth`` behaves as production ACCs do
(ISO 15622 practice, openpilot's planner; ../shared/REFERENCES.md). With the lead's rear at gap ``d``,
speed ``v_l`` and measured acceleration ``a_l``, the desired gap ``d_des = d0 + h·v`` and the set speed
``v_ref = min(v_set, speed limit)``::

    e        = d − d0 − h·v                                    spacing error
    a_follow = clip(k_p·e, −b_gap·w(v_l − v), b_gap)           spacing term, relative-speed aware
               + k_v·(v_l − v) + k_a·a_l                       speed error + lead-acceleration feed-forward
    w(Δv)    = clip(1 − Δv / v_open, 0, 1)                     1 when closing, 0 when pulling away
    a_free   = k_s·(v_ref − v)                                 speed control (coasting allowed in the
                                                               band v_ref … v_ref + overspeed)
    a_cmd    = min(a_free, a_follow)                           (a_free alone with no lead)

clipped to ``[−d_c(v), a_max(v, θ)]`` — the ISO 15622 comfort deceleration and the truck's
power-limited acceleration (TruckParams) — and rate-limited to the ISO comfort jerk.

* **Relative-speed-aware spacing term.** The response to a spacing error is limited to ±``b_gap``
  (``gap_accel_limit``, 1 m/s²), and its braking side fades out as the lead pulls away: a car that cuts
  in and drives away faster than ``v_open`` (``opening_speed``, 2 m/s) is not braked for at all — the gap
  opens by itself — while braking authority grows with closing speed through the unsaturated
  ``k_v·(v_l − v)`` and, when a stop is needed, the emergency rule. In the earlier baseline the
  braking side was unlimited below a 1 s time gap (``saturation_min_gap``, now 0 by default), so a
  cut-in that pulled away was braked at the comfort limit, harder than any production ACC.
* **Lead-acceleration feed-forward** ``k_a·a_l`` (``ka`` = 0.4): a little under half the largest
  string-stable value on this truck (0.85 on a 0.05 grid, :func:`design_cth_feedforward`), since the
  measured acceleration is a noisy, late radar derivative.
* **The MPCs' set-speed allowance.** The MPCs may exceed the set speed by ``overspeed`` (1 m/s) before
  their speed slack bites; ``cth`` likewise does not brake in that band: above ``v_ref`` it asks for no
  more deceleration than coasting (the road's resistance on the current grade), so on a descent the
  speed may rise by up to ``overspeed`` before the brakes are used.
* **The MPCs' emergency braking rule** (:func:`acc_mpc.mpc.emergency_decel` with the MPC's default
  safety parameters): when stopping behind a vehicle in the lane, which keeps braking as it measurably
  does, needs more than the comfort deceleration, the command is that need × ``EMERGENCY_MARGIN``
  (up to the brake limit). The older kinematic override — the deceleration
  ``(v − v_l)²/(2·(d − d_stop))`` needed to stop closing before the lead's rear, widening the limits to
  the brake limit when it exceeds the comfort limit — is kept beside it.

Gains (``design_cth_gains``) are chosen on the linearised closed loop of the truck: the command acts
on the acceleration through the dead time θ (Padé) and the lag τ, ``P(s) = e^{−θs}/(s²(τs+1))``. For
a string of identical followers the gap-error transfer is

    Γ(s) = E_i/E_{i−1} = P(s)(k_p + k_v s) / (1 + P(s)(k_p(1 + h s) + k_v s))

(also the position transfer X_i/X_{i−1}). The design maximises the slowest closed-loop decay rate
over a grid of ``(k_p, k_v)`` subject to: closed loop stable, ``|Γ(jω)| ≤ 1`` at all frequencies
(string stability; Γ(0) = 1), and a damping ratio of at least ``min_damping`` for the non-Padé
poles. The defaults in :class:`CTHConfig` are the design's result for h = 1.8 s, τ = 0.4 s,
θ = 0.1 s; tests/acc_mpc/test_cth.py re-verifies them with python-control.

The factory
-----------
``make_controller(name, predictor=None, **options)`` for ``cth``, ``mpc-nofuel``, ``mpc-cv``,
``mpc-oracle``, ``mpc-levelk`` (the last needs a ``predictor``). ``mpc-nofuel`` is ``mpc-cv`` with the
fuel terms of its cost switched off (:func:`without_fuel`: the fuel rate, the terminal energy value
and the braking-power cost weigh 0; tracking and comfort stay), so a report can split the saving
into the fuel cost's share (``mpc-nofuel → mpc-cv``) and the prediction's (``mpc-cv → mpc-levelk``).
Options are :class:`CTHConfig` fields for ``cth`` and
:class:`~acc_mpc.config.MPCConfig` fields (or ``config=MPCConfig(...)``) for the MPCs; an unknown
option raises ``ValueError``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from acc_mpc.config import ComfortLimits, MPCConfig
from acc_mpc.mpc import EMERGENCY_MARGIN, PredictiveMPC, emergency_decel
from acc_mpc.predictors import ConstantVelocityPredictor, current_lead, vehicles_in_ego_lane
from vehicle_models.config import require
from vehicle_models.roles import Command, Controller, Observation, Predictor
from vehicle_models.truck import TruckParams

__all__ = [
    "CONTROLLER_NAMES",
    "CTHConfig",
    "CTHController",
    "cth_gap_error_transfer",
    "design_cth_feedforward",
    "design_cth_gains",
    "make_controller",
    "string_stability_peak",
    "without_fuel",
]

CONTROLLER_NAMES = ("cth", "mpc-nofuel", "mpc-cv", "mpc-oracle", "mpc-levelk")


# ------------------------------------------------------------------------------------------------
# design and verification with python-control
# ------------------------------------------------------------------------------------------------
def cth_gap_error_transfer(
    kp: float, kv: float, time_gap: float, lag: float, dead_time: float, pade_order: int = 3, ka: float = 0.0
):
    """Γ(s) as a ``control.TransferFunction`` (dead time by a Padé approximation of ``pade_order``);
    ``ka`` adds the lead-acceleration feed-forward, ``k_a·s²`` in the numerator."""
    import control as ct

    s = ct.tf("s")
    delay = ct.tf(*ct.pade(dead_time, pade_order)) if dead_time > 0 else ct.tf([1], [1])
    plant = delay / (s * s * (lag * s + 1)) if lag > 0 else delay / (s * s)
    ctrl_follow = kp + kv * s + ka * s * s
    ctrl_loop = kp * (1 + time_gap * s) + kv * s
    return ct.minreal(plant * ctrl_follow / (1 + plant * ctrl_loop), verbose=False)


def string_stability_peak(gamma, omega: np.ndarray | None = None) -> float:
    """``max_ω |Γ(jω)|`` on a dense logarithmic grid (and python-control's L∞ norm when available)."""
    import control as ct

    w = np.logspace(-4, 2, 4000) if omega is None else omega
    mag = np.abs(gamma(1j * w))
    peak = float(np.max(mag))
    try:
        peak = max(peak, float(ct.linfnorm(gamma)[0]))
    except Exception:
        pass
    return peak


def _closed_loop_ok(gamma, min_damping: float, pade_poles: np.ndarray) -> tuple[bool, float]:
    poles = np.asarray(gamma.poles())
    if poles.size == 0 or np.any(poles.real >= -1e-9):
        return False, 0.0
    # ignore the poles the Padé approximation brings in (they are far left and not the truck's)
    own = [p for p in poles if not np.any(np.abs(pade_poles - p) < 1e-3 * max(1.0, abs(p)))]
    own = np.asarray(own if own else poles)
    damping = -own.real / np.abs(own)
    return bool(np.min(damping) >= min_damping), float(np.min(-own.real))


def design_cth_gains(
    time_gap: float = 1.8,
    lag: float = 0.4,
    dead_time: float = 0.1,
    min_damping: float = 0.5,
    kp_grid: np.ndarray | None = None,
    kv_grid: np.ndarray | None = None,
) -> tuple[float, float, float]:
    """``(k_p, k_v, peak)``: the string-stable, damped gains with the fastest slowest pole."""
    import control as ct

    kp_grid = np.round(np.arange(0.02, 0.61, 0.02), 4) if kp_grid is None else kp_grid
    kv_grid = np.round(np.arange(0.1, 1.51, 0.05), 4) if kv_grid is None else kv_grid
    pade_poles = np.roots(ct.pade(dead_time, 3)[1]) if dead_time > 0 else np.array([])
    best = None
    for kp in kp_grid:
        for kv in kv_grid:
            gamma = cth_gap_error_transfer(kp, kv, time_gap, lag, dead_time)
            ok, rate = _closed_loop_ok(gamma, min_damping, pade_poles)
            if not ok:
                continue
            peak = string_stability_peak(gamma, np.logspace(-3, 1.5, 600))
            if peak > 1.0 + 1e-6:
                continue
            if best is None or rate > best[0] + 1e-9:
                best = (rate, float(kp), float(kv), peak)
    if best is None:
        raise ValueError(
            f"design_cth_gains: no string-stable gains for h={time_gap} s, τ={lag} s, θ={dead_time} s "
            "(string stability needs roughly h > 2·(τ + θ))"
        )
    return best[1], best[2], best[3]


def design_cth_feedforward(
    kp: float,
    kv: float,
    time_gap: float = 1.8,
    lag: float = 0.4,
    dead_time: float = 0.1,
    ka_grid: np.ndarray | None = None,
) -> float:
    """The largest lead-acceleration feed-forward gain ``k_a`` on ``ka_grid`` (default 0 … 1.5 in
    steps of 0.05) for which the gap-error transfer stays string stable (``|Γ(jω)| ≤ 1``); 0 when none
    but zero is."""
    ka_grid = np.round(np.arange(0.0, 1.51, 0.05), 4) if ka_grid is None else ka_grid
    best = 0.0
    for ka in ka_grid:
        gamma = cth_gap_error_transfer(kp, kv, time_gap, lag, dead_time, ka=float(ka))
        if string_stability_peak(gamma, np.logspace(-3, 1.5, 600)) <= 1.0 + 1e-6:
            best = max(best, float(ka))
    return best


# ------------------------------------------------------------------------------------------------
# the controller
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CTHConfig:
    """Production-like constant-time-gap ACC (module docstring). Gains from :func:`design_cth_gains`
    and :func:`design_cth_feedforward` (h = 1.8 s, τ = 0.4 s, θ = 0.1 s)."""

    time_gap: float = 1.8  # s, same default as the MPC
    standstill_gap: float = 5.0  # m
    kp: float = 0.28  # 1/s², gap-error gain (design_cth_gains)
    kv: float = 0.35  # 1/s, speed-difference gain (design_cth_gains)
    ka: float = 0.4  # lead-accel feed-forward, under half the string-stable 0.85 (design_cth_feedforward)
    ks: float = 0.3  # 1/s, set-speed gain on a free road
    gap_accel_limit: float = 1.0  # m/s², |k_p·gap error| is saturated here (a cut-in is not an emergency)
    opening_speed: float = 2.0  # m/s, a lead pulling away this much faster gets no braking from the gap term
    saturation_min_gap: float = 0.0  # s, below this time gap the braking side is not saturated (0: never)
    overspeed: float = 1.0  # m/s, above the set speed before braking (coasting only), as the MPCs' overspeed
    emergency_braking: bool = True  # the MPCs' emergency rule (acc_mpc.mpc.emergency_decel)
    stop_margin: float = 2.0  # m, kept when the kinematic override brakes
    comfort: ComfortLimits = field(default_factory=ComfortLimits)
    truck: TruckParams = field(default_factory=TruckParams)

    def __post_init__(self) -> None:
        for name in ("time_gap", "kp", "kv", "ks", "gap_accel_limit"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "CTHConfig", name, f"positive, got {value}")
        for name in (
            "standstill_gap",
            "stop_margin",
            "saturation_min_gap",
            "ka",
            "overspeed",
            "opening_speed",
        ):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "CTHConfig", name, f"≥ 0, got {value}")


class CTHController:
    """The ``cth`` baseline (see the module docstring). Implements the Controller role."""

    needs_true_future = False

    def __init__(self, config: CTHConfig | None = None, name: str = "cth") -> None:
        self.config = config or CTHConfig()
        self.name = name
        # the MPCs' emergency rule with the MPCs' default safety parameters and this controller's comfort
        self._safety = MPCConfig(
            comfort=self.config.comfort, ego_safe_decel=self.config.truck.max_brake_decel
        )
        self.reset()

    def reset(self) -> None:
        """Forget the previous command (rate limiter)."""
        self._prev: float | None = None

    def step(self, observation: Observation) -> Command:
        t0 = time.perf_counter()
        cfg, obs = self.config, observation
        try:
            ego = obs.scene.ego
        except (ValueError, KeyError, AttributeError) as exc:
            return Command(0.0, fallback=f"bad input: no ego ({exc})")
        bad = [
            f"{n}={val!r}"
            for n, val in (("set_speed", obs.set_speed), ("dt", obs.dt), ("grade", obs.grade))
            if not (isinstance(val, (int, float)) and math.isfinite(val))
        ]
        if bad or not obs.dt > 0:
            a = -1.0 if ego.v > 0 else 0.0
            self._prev = a
            return Command(a, fallback="bad input: " + (", ".join(bad) or f"dt={obs.dt!r}") + "; braking")
        v = ego.v
        v_ref = min(max(obs.set_speed, 0.0), obs.scene.road.speed_limit)
        a = cfg.ks * (v_ref - v)
        if v_ref < v <= v_ref + cfg.overspeed:  # in the allowance band: coast, do not brake
            coast = -float(cfg.truck.resistance_force(v, obs.grade)) / cfg.truck.effective_mass
            a = max(a, coast)
        decel_limit = cfg.comfort.decel(v)
        jerk_limit = cfg.comfort.jerk(v)
        emergency = False
        lead = current_lead(obs.scene)
        if lead is not None:
            gap = lead.rear - ego.x
            gap_term = cfg.kp * (gap - cfg.standstill_gap - cfg.time_gap * v)
            # a large spacing error is closed gently, and not braked for at all when the lead pulls away
            opening = min(max(1.0 - (lead.v - v) / cfg.opening_speed, 0.0), 1.0)
            lower = (
                -cfg.gap_accel_limit * opening
                if gap >= cfg.standstill_gap + cfg.saturation_min_gap * v
                else -np.inf
            )
            gap_term = float(np.clip(gap_term, lower, cfg.gap_accel_limit))
            a_lead = float(lead.a) if math.isfinite(lead.a) else 0.0
            a_follow = gap_term + cfg.kv * (lead.v - v) + cfg.ka * a_lead
            a = min(a, a_follow)
            closing = v - lead.v
            room = gap - cfg.stop_margin
            if closing > 0:
                need = closing * closing / (2.0 * max(room, 0.1))
                if need > decel_limit or room <= 0:
                    emergency = True
                    a = min(a, -need)
        if cfg.emergency_braking:
            need = emergency_decel(ego, vehicles_in_ego_lane(obs.scene), self._safety)
            if need > decel_limit:
                emergency = True
                a = min(a, -min(need * EMERGENCY_MARGIN, self._safety.ego_safe_decel))
        b_max = cfg.truck.max_brake_decel
        lo = -b_max if emergency else -decel_limit
        hi = min(float(cfg.truck.max_acceleration(v, obs.grade)), cfg.comfort.max_accel)
        a = float(np.clip(a, lo, max(hi, lo)))
        if self._prev is not None and not emergency:
            step = jerk_limit * obs.dt
            a = float(np.clip(a, self._prev - step, self._prev + step))
        self._prev = a
        return Command(a, solve_ms=(time.perf_counter() - t0) * 1e3, info={"emergency": float(emergency)})


# ------------------------------------------------------------------------------------------------
# factory
# ------------------------------------------------------------------------------------------------
def _build_config(cls, options: dict, owner: str):
    config = options.pop("config", None)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ValueError(
            f"{owner}: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}"
        )
    if config is None:
        return cls(**options)
    if not isinstance(config, cls):
        raise ValueError(f"{owner}: config must be a {cls.__name__}")
    return dataclasses.replace(config, **options) if options else config


def without_fuel(config: MPCConfig) -> MPCConfig:
    """``config`` with the fuel terms of the cost at zero weight (fuel rate, terminal energy value,
    braking power): what ``mpc-nofuel`` plans with."""
    weights = dataclasses.replace(config.weights, fuel=0.0, terminal_energy=0.0, brake_energy=0.0)
    return dataclasses.replace(config, weights=weights)


def make_controller(name: str, predictor: Predictor | None = None, **options) -> Controller:
    """The controller ``name`` (one of :data:`CONTROLLER_NAMES`).

    ``predictor`` is required for ``mpc-levelk`` (any object with the Predictor protocol) and
    refused for the others; ``options`` are configuration fields (see the module docstring); the MPCs
    also take ``solver=`` (overrides ``MPCConfig.solver``).
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(
            f"make_controller: unknown controller {name!r}; choose from {', '.join(CONTROLLER_NAMES)}"
        )
    if name != "mpc-levelk" and predictor is not None:
        raise ValueError(f"make_controller: {name} takes no predictor (only mpc-levelk does)")
    if name == "cth":
        return CTHController(_build_config(CTHConfig, dict(options), "cth"))
    opts = dict(options)
    solver = opts.pop("solver", None)
    config = _build_config(MPCConfig, opts, name)
    if name == "mpc-cv":
        return PredictiveMPC(ConstantVelocityPredictor(), config, name="mpc-cv", solver=solver)
    if name == "mpc-nofuel":
        return PredictiveMPC(
            ConstantVelocityPredictor(), without_fuel(config), name="mpc-nofuel", solver=solver
        )
    if name == "mpc-oracle":
        return PredictiveMPC(None, config, oracle=True, name="mpc-oracle", solver=solver)
    if predictor is None:
        raise ValueError("make_controller: mpc-levelk needs a predictor (the level-k/fusion predictor)")
    return PredictiveMPC(predictor, config, name="mpc-levelk", solver=solver)
