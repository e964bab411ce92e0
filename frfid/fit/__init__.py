"""Weighted least-squares transfer-function fits of FRF data (the frsfit replacement).

Library entry points: :func:`fit_frf` (arrays) and :func:`fit_file` (an HDF5 file with a
``/frf`` group); :func:`write_fits` / :func:`read_fits` store and read ``/fit``. See
docs/FIT.md.

Examples
--------
>>> import numpy as np
>>> f = np.logspace(-1, 1.3, 100)
>>> s = 2j * np.pi * f
>>> r = fit_frf(f, 1.25 / (s * (0.1 * s + 1)))
>>> round(r.value("K"), 6), round(r.value("tau"), 6), type(r.tf()).__name__
(1.25, 0.1, 'TransferFunction')
"""

from frfid.fit.api import FileFit, fit_file, fit_frf, make_structure
from frfid.fit.models import JOINT_MODEL, ModelStructure
from frfid.fit.result import FitResult
from frfid.fit.store import read_fits, write_fits

__all__ = [
    "JOINT_MODEL",
    "FileFit",
    "FitResult",
    "ModelStructure",
    "fit_file",
    "fit_frf",
    "make_structure",
    "read_fits",
    "write_fits",
]
