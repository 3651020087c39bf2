"""The fuel-aware ACC MPC, its constraint builder and the baseline controllers.

Public surface (see docs/mpc.md):

* :func:`make_controller` — ``cth``, ``mpc-nofuel``, ``mpc-cv``, ``mpc-oracle``, ``mpc-levelk``;
* :class:`PredictiveMPC` — the MPC as a Controller, with any Predictor;
* :class:`MPCConfig`, :class:`MPCWeights`, :class:`ComfortLimits` — its configuration;
* :class:`ConstantVelocityPredictor` — the lead at constant velocity (Predictor protocol);
* :class:`CTHController`, :class:`CTHConfig` — the constant-time-gap baseline.

CasADi is imported by the MPC modules; importing this package imports them.
"""

from acc_mpc.baselines import CONTROLLER_NAMES, CTHConfig, CTHController, make_controller
from acc_mpc.config import ComfortLimits, MPCConfig, MPCWeights
from acc_mpc.mpc import LongitudinalMPC, PredictiveMPC
from acc_mpc.predictors import ConstantVelocityPredictor

__all__ = [
    "CONTROLLER_NAMES",
    "CTHConfig",
    "CTHController",
    "ComfortLimits",
    "ConstantVelocityPredictor",
    "LongitudinalMPC",
    "MPCConfig",
    "MPCWeights",
    "PredictiveMPC",
    "make_controller",
]
