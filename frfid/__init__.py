"""frfid: closed-loop FRF identification, transfer-function fits, loop shaping and
bilateral teleoperation simulation.

The pipeline has one subpackage per stage, each a pure numeric core:

- :mod:`frfid.measure`: simulated rig, excitation signals, FRF estimation (two routes).
- :mod:`frfid.fit`: weighted least-squares transfer-function fits of FRF data.
- :mod:`frfid.tune`: loop-shaped lead + integrator + low-pass controllers.
- :mod:`frfid.kinematics`: forward/inverse kinematics and Jacobians of both robots.
- :mod:`frfid.simulate`: bilateral master/slave teleoperation simulator.

The main entry points are importable from the top: ``frfid.read_frf``, ``frfid.fit_frf``,
``frfid.fit_file``, ``frfid.design_controller``, ``frfid.tune_joint``,
``frfid.margins_from_frf``, ``frfid.margins_from_model``, ``frfid.run_scenario`` (see
``__all__``). Called on an :class:`~frfid.frf.FRF` from :func:`~frfid.fileformat.read_frf`,
they give the numbers the CLI gives.

Shared concepts live at the top: :mod:`frfid.robots` (robot descriptions),
:mod:`frfid.frf` (the FRF container) and :mod:`frfid.fileformat` (the HDF5 file).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("frfid")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

# The main entry points, imported on first use (python-control and numba take seconds
# to import; `import frfid` stays instant).
_EXPORTS = {
    "FRF": "frfid.frf",
    "FrfidError": "frfid.errors",
    "read_frf": "frfid.fileformat",
    "fit_frf": "frfid.fit.api",
    "fit_file": "frfid.fit.api",
    "design_controller": "frfid.tune.design",
    "tune_joint": "frfid.tune.evaluate",
    "margins_from_frf": "frfid.tune.margins",
    "margins_from_model": "frfid.tune.margins",
    "run_scenario": "frfid.simulate.engine",
    "load_scenario": "frfid.simulate.scenario",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):  # PEP 562: lazy exports
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'frfid' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
