"""frfid.shape: interactive loop shaping in the browser against the measured FRF.

:func:`frfid.shape.core.update` is the numeric core (chain + FRF -> every view and the
margins; no web dependency); :func:`app` builds the Panel page (needs the optional
extra ``pip install "frfid[shape]"``) and returns the object a Jupyter notebook shows;
``frfid shape FILE`` serves it on 127.0.0.1. docs/SHAPE.md explains the page.
"""

from __future__ import annotations

from typing import Any

__all__ = ["app", "single_thread_blas"]


def single_thread_blas() -> None:
    """Run BLAS/LAPACK single-threaded in this process (the ``frfid shape`` server).

    The page's matrices are tiny (order <= ~12): a multi-threaded OpenBLAS spends ~8 ms
    handing each small matrix exponential or eigenvalue call to its threads, more than an
    update's whole work. A notebook user may call it too; it is process-wide.
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def app(path: Any, joint: int = 1, **kwargs: Any) -> Any:
    """The shaping page for the frfid file ``path`` as a Panel object (notebook-ready).

    Parameters
    ----------
    path : str or Path
        frfid HDF5 file with /frf (and optionally /fit and /tune).
    joint : int
        The joint shown first (1-based).
    **kwargs
        Passed to :class:`frfid.shape.page.ShapeApp`.

    Returns
    -------
    panel.viewable.Viewable

    Raises
    ------
    FrfidError
        Panel missing (install ``frfid[shape]``), or a bad file / joint.
    """
    from frfid.shape.page import ShapeApp

    return ShapeApp(path, joint=joint, **kwargs).layout
