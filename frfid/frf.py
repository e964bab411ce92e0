"""The FRF container shared by every stage.

An :class:`FRF` holds a measured frequency response matrix in the python-control order
(outputs x inputs x frequency) with frequencies in Hz, plus what the measurement knows
about it: the other route's estimate, the sensitivities, coherence and a standard
deviation per line. Only ``freq_hz`` and ``H`` are required, so an FRF exported from an
analyser is a valid FRF.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from frfid.errors import FrfidError

if TYPE_CHECKING:  # python-control takes ~0.7 s to import: to_frd imports it when called
    import control

__all__ = ["FRF"]


@dataclass
class FRF:
    """A frequency response matrix with its measurement statistics.

    Attributes
    ----------
    freq_hz : ndarray, shape (F,)
        Frequency lines in Hz, strictly increasing, positive.
    H : ndarray, shape (n_out, n_in, F), complex
        Plant FRF, route PS/S (the default estimate).
    H_sens : ndarray, shape (n_out, n_in, F), complex, optional
        Plant FRF, route (S^-1 - I)/C (needs the measurement controller).
    S : ndarray, shape (n_in, n_in, F), complex, optional
        Input sensitivity u/d.
    PS : ndarray, shape (n_out, n_in, F), complex, optional
        Process sensitivity y/d.
    coherence : ndarray, shape (n_out, n_in, F), optional
        Coherence between the excitation of input j and output i, in [0, 1].
    H_std : ndarray, shape (n_out, n_in, F), optional
        Standard deviation of the complex estimate ``H`` per line (same units as H).
    fs_hz : float, optional
        Sample rate of the record the FRF was estimated from, Hz (None: unknown).
    input_kind : {"command", "measured"} or None
        What the input channel u is: ``"command"``, the held (zero-order-hold) output of a
        sampled controller, so H carries the hold's delay 1/(2 fs) relative to the
        continuous plant; ``"measured"``, a sampled measurement like y, so it does not
        (:attr:`hold_delay_s` is 0). None: unknown (treated as measured).
    extras : dict of str to ndarray
        Further per-line datasets of some estimators (last axis F), written under
        ``/frf`` by name (e.g. the LPM/LRM transient ``transient_y``, the multisine BLA's
        ``H_std_noise``); see docs/FORMAT.md. Empty by default.

    Examples
    --------
    >>> f = np.array([1.0, 2.0])
    >>> frf = FRF(f, np.ones((1, 1, 2), complex))
    >>> frf.to_frd().omega
    array([ 6.28318531, 12.56637061])
    """

    freq_hz: np.ndarray
    H: np.ndarray
    H_sens: np.ndarray | None = None
    S: np.ndarray | None = None
    PS: np.ndarray | None = None
    coherence: np.ndarray | None = None
    H_std: np.ndarray | None = None
    fs_hz: float | None = None
    input_kind: str | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.freq_hz = np.asarray(self.freq_hz, dtype=float)
        self.H = np.asarray(self.H, dtype=complex)
        if self.freq_hz.ndim != 1 or self.H.ndim != 3 or self.H.shape[2] != self.freq_hz.size:
            raise FrfidError(
                f"FRF: expected freq_hz (F,) and H (n_out, n_in, F), got {self.freq_hz.shape}"
                f" and {self.H.shape}"
            )

    @property
    def hold_delay_s(self) -> float:
        """The zero-order hold's delay in the data, s: ``1 / (2 fs)`` for a held command
        input (``input_kind == "command"`` and ``fs_hz`` known), else 0.

        Examples
        --------
        >>> FRF(np.array([1.0]), np.ones((1, 1, 1)), fs_hz=1e3, input_kind="command").hold_delay_s
        0.0005
        >>> FRF(np.array([1.0]), np.ones((1, 1, 1)), fs_hz=1e3, input_kind="measured").hold_delay_s
        0.0
        """
        if self.input_kind != "command" or not self.fs_hz or not np.isfinite(self.fs_hz):
            return 0.0
        return 0.5 / float(self.fs_hz)

    @property
    def omega(self) -> np.ndarray:
        """Frequency lines in rad/s, shape (F,)."""
        return 2 * np.pi * self.freq_hz

    @property
    def shape(self) -> tuple[int, int]:
        """(n_out, n_in)."""
        return self.H.shape[0], self.H.shape[1]

    def to_frd(self, route: str = "ps_s") -> control.FrequencyResponseData:
        """Return the plant FRF as :class:`control.FrequencyResponseData` (omega in rad/s).

        Parameters
        ----------
        route : {"ps_s", "sens"}
            ``"ps_s"`` for H = PS S^-1 (default), ``"sens"`` for H = (S^-1 - I) C^-1.
        """
        import control

        data = self.H if route == "ps_s" else self.H_sens
        if data is None:
            raise FrfidError(f"FRF: route {route!r} is not available in this FRF")
        return control.frd(data, self.omega)

    def element(self, i: int, j: int) -> FRF:
        """The SISO FRF of output i, input j (0-based), with its statistics."""

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[i : i + 1, j : j + 1, :]

        return FRF(
            self.freq_hz,
            self.H[i : i + 1, j : j + 1, :],
            H_sens=pick(self.H_sens),
            S=None,
            PS=pick(self.PS),
            coherence=pick(self.coherence),
            H_std=pick(self.H_std),
            fs_hz=self.fs_hz,
            input_kind=self.input_kind,
        )
