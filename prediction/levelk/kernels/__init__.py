"""The level-k game's compiled kernels (numba, cached on disk).

* :mod:`~prediction.levelk.kernels.setup` — the game's inputs from a scene's arrays;
* :mod:`~prediction.levelk.kernels.game` — Algorithm 1 bottom-up (rollouts, values, labels, quantal
  responses) and :func:`~prediction.levelk.kernels.game.game_params`, the one place its parameter
  arrays are packed;
* :mod:`~prediction.levelk.kernels.targets` — eqs. 3–4, hypotheses and maneuver sequences of targets;

Kernels that call compiled code of other modules are named after
:func:`vehicle_models.compiled.dependency_tag`, so numba's cache cannot serve a stale one.
"""

from prediction.levelk.kernels.game import game_kernel, game_params
from prediction.levelk.kernels.setup import setup_kernel
from prediction.levelk.kernels.targets import sequence_kernel, targets_kernel

__all__ = [
    "game_kernel",
    "game_params",
    "sequence_kernel",
    "setup_kernel",
    "targets_kernel",
]
