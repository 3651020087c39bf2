"""Level-k game-theoretic maneuver prediction (seed eqs. 1–8, Algorithm 1), computed bottom-up.

Algorithm (one scene, ``m`` vehicles, levels ``0 … K``):

1. **"No action" tracks.** All vehicles keep (car following in their lane, reacting to each other):
   one joint rollout of the ``m`` vehicles.
2. **Level 0.** Every vehicle's candidate policies (:mod:`prediction.levelk.policies`) are rolled out
   against the others' "no action" tracks (fixed: the others do not react to the candidate), scored
   with the discounted reward (:mod:`prediction.levelk.reward`, eqs. 1–2); the arg-max is the vehicle's
   level-0 best response.
3. **Level k.** Every vehicle's candidates are rolled out against the others' level-(k−1) best-response
   trajectories and scored; the arg-max is its level-k best response.

Each (vehicle, level) is computed once; one level is one batched rollout of all vehicles' candidates
(``m × P``) against ``m`` tracks and one reward pass over ``(candidates, others, time)``, both in one
compiled call per scene (no Python per vehicle or per level). The cost is ``(K+1)·m·P·m·T``:
quadratic in ``m``.

**Quantal response.** Besides the arg-max, each (vehicle, level) has a softmax distribution over its
candidates with temperature ``temperature`` (value units: reward per step, see the reward module).
With ``aggregation = "maneuver"`` (default) the softmax is taken over *maneuvers* first, each valued by
its best candidate, then within a maneuver over its candidates: a maneuver that can start at five
times must not get five times the probability of "keep", which has one policy. ``"policy"`` is the
plain softmax over all candidates (summed per maneuver for the probabilities).

**Target prediction (eqs. 3–4).** For a target ``i`` with belief ``P_i(k)`` over its level::

    p_i(policy) = Σ_k P_i(k) · π_i^k(policy)   (π_i^k: the quantal response of i at level k, i.e. to
                                                the others playing level k−1, or "no action" for k=0)

The probability of a maneuver sums over the candidates labelled with it.

**Labels** (``labelling``). By default a candidate is labelled by what its rollout *does*, as the
evaluation protocol (../shared/DESIGN.md) labels recorded tracks: ``left``/``right`` when it crosses a
lane marking within ``label_horizon`` (3 s), else ``accelerate``/``decelerate`` when its speed changes
by at least ``label_speed_change`` (1 m/s) over that horizon, else ``keep``. Reasons: the probabilities
are then directly comparable with the ground truth and with the SVM they are fused with; and a
maneuver that starts late (accelerate at 4 s) behaves like keep within the horizon and is counted as
keep, instead of inflating its maneuver with near-copies of keep. Consequences: a vehicle whose
"no action" is braking behind a slower leader is predicted to *decelerate*; a 1 s accelerate pulse
that changes speed by less than 1 m/s is keep. ``labelling = "policy"`` labels by the policy's first
non-keep decision instead (the driver's intent; a lane change in progress still counts as one).

**Hypotheses.** Per target, per maneuver, the single most probable (level, candidate) trajectory
carries the maneuver's whole probability; the ``max_hypotheses`` most probable maneuvers above
``min_hypothesis_probability`` are kept (the most likely one always), so the hypotheses' probabilities
sum to at most 1 and the MPC gets few constraints. ``in_ego_lane`` is the rule of
:func:`vehicle_models.roles.lane_occupancy` (the body overlaps the ego's lane at prediction time by
more than ``roles.OCCUPANCY_OVERLAP``), evaluated in the same compiled pass as the hypotheses (the
tests check it against ``lane_occupancy``); all False when the scene has no ego.

**Implementation.** A policy that starts its maneuver at decision ``d`` is "no action" until then, so
its rollout and partial reward are copied from the vehicle's "no action" candidate up to that step
(38 % fewer steps with the default family; bit-identical). A :class:`LevelKPredictor` reuses its
rollout memory (:class:`Workspace`) from cycle to cycle.

Choices (configurable in :class:`LevelKConfig`):

* **The ego** (the ACC truck) is a player only if ``ego_plays``; by default it is modelled by the
  others as "no action" (an ACC truck holds its lane and follows its leader), which also keeps it out
  of the targets' candidates. Its own "prediction", when asked for, is then keep.
* **Lane changes in progress** at the start (measured lateral speed above ``lane_change_speed``) are
  continued by every candidate (:func:`vehicle_models.maneuvers.infer_lane_change`), so a vehicle
  half-way into the ego's lane is predicted to finish the cut-in.
* **Neighbourhood.** Real-data scenes have no ego and many vehicles: each target is predicted in the
  sub-scene of at most ``neighbourhood.max_vehicles`` vehicles nearest to it within a window, so the
  cost per target stays bounded. Scenes with an ego use one game on the ego's neighbourhood, shared
  by all targets in it (a target outside it gets its own).
* **Overlapping vehicles at the start** (noisy data) are a defined result, not an error: every
  candidate of an overlapping pair pays the collision term while the bodies overlap, so the game
  prefers the candidates that separate them.

Layout: :mod:`~prediction.levelk.config` (:class:`LevelKConfig`), :mod:`~prediction.levelk.policies`
(candidate policies), :mod:`~prediction.levelk.reward` (eqs. 1–2), :mod:`~prediction.levelk.belief`
(eqs. 6–8), :mod:`~prediction.levelk.games` (:func:`solve_levels`, predictions),
:mod:`~prediction.levelk.targets` (neighbourhoods, games to play), :mod:`~prediction.levelk.solution`
(:class:`LevelKSolution`), :mod:`~prediction.levelk.kernels` (compiled code),
:mod:`~prediction.levelk.predictor` (:class:`LevelKPredictor`).
"""

from prediction.levelk.config import N_MANEUVERS as N_MANEUVERS
from prediction.levelk.config import Aggregation, Labelling, LevelKConfig, Neighbourhood, load_config
from prediction.levelk.games import (
    Workspace,
    best_response,
    lane_bounds_of,
    predict_scene,
    predict_targets,
    solve_levels,
)
from prediction.levelk.predictor import LevelKPredictor
from prediction.levelk.solution import LevelKSolution, Policy, SequenceCodes
from prediction.levelk.targets import default_targets, neighbourhood
from prediction.levelk.targets import plan_games as plan_games

__all__ = [
    "Aggregation",
    "Labelling",
    "LevelKConfig",
    "LevelKPredictor",
    "LevelKSolution",
    "Neighbourhood",
    "Policy",
    "SequenceCodes",
    "Workspace",
    "best_response",
    "default_targets",
    "lane_bounds_of",
    "load_config",
    "neighbourhood",
    "predict_scene",
    "predict_targets",
    "solve_levels",
]
