"""Closed-loop FRF identification: the pure numeric core of ``frfid measure``.

Modules (one concept each):

- :mod:`frfid.measure.excitation`: :class:`ExcitationSpec`, :func:`make_excitation`
  (band-limited noise, multisines).
- :mod:`frfid.measure.rig`: :func:`simulate_rig`, the sampled nonlinear closed loop of a
  robot's "true" joints, returning :class:`Experiments`; :func:`discrete_controllers`,
  :func:`controller_frf`, :func:`sampled_true_frf`.
- :mod:`frfid.measure.estimate`: :func:`estimate_frf` (both routes, MIMO, Welch or
  multisine), :class:`SpectralSettings`, :class:`MultisineInfo`.
- :mod:`frfid.measure.local`: the local polynomial / rational methods (LPM, LRM) behind
  ``estimate_frf(..., method="lpm" | "lrm")``, :class:`LocalSettings`.
- :mod:`frfid.measure.summary`: :func:`summarize`, the per-joint table.

Typical use (what ``frfid measure --robot slave`` does, minus the file):

>>> from frfid.robots import load_robot
>>> from frfid.measure import ExcitationSpec, simulate_rig, estimate_frf, controller_frf
>>> robot = load_robot("slave")
>>> exp = simulate_rig(robot, ExcitationSpec(), fs_hz=1000.0, duration_s=8.0, seed=1)
>>> frf = estimate_frf(exp.d, exp.u, exp.y, exp.fs_hz,
...                    controller_frf=controller_frf(robot, exp.fs_hz),
...                    multisine=exp.multisine_info(), excited=exp.excited)
>>> frf.H.shape[:2]
(3, 3)

:func:`measure_robot` does the two calls in one.
"""

from __future__ import annotations

from collections.abc import Callable

from frfid.frf import FRF
from frfid.measure.estimate import (
    MultisineInfo,
    SpectralSettings,
    cross_spectra,
    default_nperseg,
    estimate_frf,
    sensitivity_route,
)
from frfid.measure.excitation import Excitation, ExcitationSpec, make_excitation
from frfid.measure.local import LocalSettings
from frfid.measure.rig import (
    Experiments,
    controller_frf,
    discrete_controllers,
    sampled_true_frf,
    simulate_rig,
)
from frfid.measure.summary import summarize
from frfid.robots import Robot

__all__ = [
    "Excitation",
    "ExcitationSpec",
    "Experiments",
    "LocalSettings",
    "MultisineInfo",
    "SpectralSettings",
    "controller_frf",
    "cross_spectra",
    "default_nperseg",
    "discrete_controllers",
    "estimate_frf",
    "make_excitation",
    "measure_robot",
    "sampled_true_frf",
    "sensitivity_route",
    "simulate_rig",
    "summarize",
]


def measure_robot(
    robot: Robot,
    spec: ExcitationSpec | None = None,
    fs_hz: float = 4000.0,
    duration_s: float = 100.0,
    seed: int | None = 0,
    settings: SpectralSettings | None = None,
    progress: Callable[[float], None] | None = None,
    use_numba: bool = True,
    method: str = "welch",
    local: LocalSettings | None = None,
    band_hz: tuple[float, float] | None = None,
) -> tuple[Experiments, FRF]:
    """Simulate the experiments and estimate the FRF (route 1 with the discrete controllers).

    ``spec`` None: ``ExcitationSpec()`` (noise, robot-file RMS, 0.1-200 Hz); ``settings``
    None: ``SpectralSettings()``. Other arguments as :func:`simulate_rig`.

    ``method`` / ``local`` / ``band_hz`` are passed to :func:`estimate_frf` (``"welch"``,
    ``"lpm"`` or ``"lrm"``; see :mod:`frfid.measure.local`).

    ``progress`` receives fractions in (0, 1]: 0..0.9 during the simulation, 1.0 when the
    estimate is done.

    Returns
    -------
    (Experiments, FRF)
    """
    def sim_progress(x: float) -> None:
        if progress is not None:
            progress(0.9 * x)

    spec = ExcitationSpec() if spec is None else spec
    settings = SpectralSettings() if settings is None else settings
    exp = simulate_rig(robot, spec, fs_hz, duration_s, seed, sim_progress, use_numba)
    frf = estimate_frf(
        exp.d,
        exp.u,
        exp.y,
        exp.fs_hz,
        controller_frf=controller_frf(robot, exp.fs_hz),
        settings=settings,
        multisine=exp.multisine_info(),
        excited=exp.excited,
        method=method,
        local=local,
        band_hz=band_hz,
    )
    if progress is not None:
        progress(1.0)
    return exp, frf
