"""frfid: closed-loop FRF identification, transfer-function fits, loop shaping and
bilateral teleoperation simulation.

The pipeline has one subpackage per stage, each a pure numeric core:

- :mod:`frfid.measure`: simulated rig, excitation signals, FRF estimation (two routes).
- :mod:`frfid.fit`: weighted least-squares transfer-function fits of FRF data.
- :mod:`frfid.tune`: loop-shaped lead + integrator + low-pass controllers.
- :mod:`frfid.kinematics`: forward/inverse kinematics and Jacobians of both robots.
- :mod:`frfid.simulate`: bilateral master/slave teleoperation simulator.

Shared concepts live at the top: :mod:`frfid.robots` (robot descriptions),
:mod:`frfid.frf` (the FRF container) and :mod:`frfid.fileformat` (the HDF5 file).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("frfid")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
