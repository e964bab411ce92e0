"""frfid.tune: loop-shaped lead + integrator + low-pass controllers (the Shapeit step).

Per joint, C(s) = k (s/wz+1)/(s/wp+1) (s+wi)/s 1/(s/wlp+1) (the report's eq. 3.14) is
shaped so that L = H C crosses 0 dB at the requested bandwidth with a phase-margin
target, on the fitted model or directly on the measured FRF; the same controller is then
checked on both (margins, closed-loop poles, Nyquist count) and discretised (Tustin).

Modules: :mod:`~frfid.tune.structure` (the controller), :mod:`~frfid.tune.design`
(the shaping rule), :mod:`~frfid.tune.margins` (margins on models and on data),
:mod:`~frfid.tune.discretize`, :mod:`~frfid.tune.evaluate` (one joint end to end),
:mod:`~frfid.tune.store` (the /tune group), :mod:`~frfid.tune.plots`.

Examples
--------
>>> import control
>>> from frfid.tune import design_controller, margins_from_model
>>> H = control.tf([1.25], [0.1, 1.0, 0.0])
>>> d = design_controller(H, bandwidth_hz=4.0, phase_margin_deg=45.0)
>>> m = margins_from_model(H * d.controller)
>>> round(m.crossover_hz, 9), round(m.phase_margin_deg, 9)
(4.0, 45.0)
"""

from frfid.tune.design import (
    Design,
    DesignSpec,
    design_controller,
    design_on_frf,
    design_on_model,
)
from frfid.tune.discretize import DEFAULT_RATE_HZ, discretize
from frfid.tune.evaluate import JointPlant, TuneResult, tune_joint
from frfid.tune.margins import (
    LoopMargins,
    margins_from_frf,
    margins_from_model,
    nyquist_unstable_poles,
)
from frfid.tune.structure import ControllerParams, controller_response, controller_tf

__all__ = [
    "DEFAULT_RATE_HZ",
    "ControllerParams",
    "Design",
    "DesignSpec",
    "JointPlant",
    "LoopMargins",
    "TuneResult",
    "controller_response",
    "controller_tf",
    "design_controller",
    "design_on_frf",
    "design_on_model",
    "discretize",
    "margins_from_frf",
    "margins_from_model",
    "nyquist_unstable_poles",
    "tune_joint",
]
