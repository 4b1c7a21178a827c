"""Per-sample sensor filters of the reference DUT: a 2nd-order Butterworth low-pass biquad.

The coefficients are computed once, when the DUT starts, by the same steps and
the same numpy operations as :func:`scipy.signal.butter` (analogue prototype
poles, pre-warping, bilinear transform, polynomial expansion), so they equal
scipy's bit for bit (``tests/test_dut_filters.py`` checks) without the DUT
importing scipy (about a second of start-up).  Every sample afterwards is the
transposed direct-form-II difference equation in plain Python (five multiplies, four adds), which costs far less per
sample than any scipy call.  The DUT filters the chamber and tank pressures with
it before the controller sees them, as firmware would after its ADC.
"""

from __future__ import annotations

import math

from hil_shared.errors import ConfigError


def butter2_lowpass(cutoff_Hz: float, sample_rate_Hz: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``(b, a)`` of a 2nd-order Butterworth low-pass (bilinear transform, -3 dB at ``cutoff_Hz``)."""
    nyquist = 0.5 * sample_rate_Hz
    if not (math.isfinite(cutoff_Hz) and 0.0 < cutoff_Hz < nyquist):
        raise ConfigError(
            f"Butterworth filter: cutoff {cutoff_Hz!r} Hz must lie in (0, {nyquist:g}) Hz "
            f"(the Nyquist frequency at {sample_rate_Hz:g} Hz)"
        )
    import numpy as np

    # scipy.signal.butter(2, Wn, btype="low") step by step (buttap, lp2lp_zpk, bilinear_zpk, zpk2tf)
    wn = cutoff_Hz / nyquist
    poles = -np.exp(1j * np.pi * np.arange(-1, 2, 2) / 4)  # 2nd-order Butterworth prototype, unit cutoff
    fs = 2.0  # scipy's normalised sampling rate
    warped = 2 * fs * np.tan(np.pi * wn / fs)
    poles = warped * poles
    gain = 1.0 * warped ** 2
    fs2 = 2.0 * fs
    poles_z = (fs2 + poles) / (fs2 - poles)
    zeros_z = np.append((fs2 + np.array([])) / (fs2 - np.array([])), -np.ones(2))
    gain_z = gain * np.real(np.prod(fs2 - np.array([])) / np.prod(fs2 - poles))
    b = (gain_z * np.poly(zeros_z)).real
    a = np.poly(poles_z).real
    return (float(b[0]), float(b[1]), float(b[2])), (float(a[0]), float(a[1]), float(a[2]))

class Biquad:
    """One second-order IIR section, ``y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) x``.

    The state starts at rest; :meth:`prime` sets it to the steady state of a
    constant input, so the first sample passes through without a start-up
    transient (the DUT primes with its first reading).
    """

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "z1", "z2", "primed")

    def __init__(self, b: tuple[float, float, float], a: tuple[float, float, float]) -> None:
        if a[0] == 0.0:
            raise ConfigError(f"Biquad: a[0] must be non-zero, got a = {a!r}")
        a0 = float(a[0])
        self.b0, self.b1, self.b2 = b[0] / a0, b[1] / a0, b[2] / a0
        self.a1, self.a2 = a[1] / a0, a[2] / a0
        self.z1 = 0.0
        self.z2 = 0.0
        self.primed = False

    @classmethod
    def butter_lowpass(cls, cutoff_Hz: float, sample_rate_Hz: float) -> "Biquad":
        """A 2nd-order Butterworth low-pass section."""
        return cls(*butter2_lowpass(cutoff_Hz, sample_rate_Hz))

    @property
    def dc_gain(self) -> float:
        """Gain at 0 Hz."""
        return (self.b0 + self.b1 + self.b2) / (1.0 + self.a1 + self.a2)

    def gain_at(self, f_Hz: float, sample_rate_Hz: float) -> float:
        """Magnitude of the frequency response at ``f_Hz``."""
        w = 2.0 * math.pi * f_Hz / sample_rate_Hz
        z1 = complex(math.cos(w), -math.sin(w))  # z^-1
        z2 = z1 * z1
        return abs((self.b0 + self.b1 * z1 + self.b2 * z2) / (1.0 + self.a1 * z1 + self.a2 * z2))

    def reset(self) -> None:
        """Back to rest (zero state, not primed)."""
        self.z1 = 0.0
        self.z2 = 0.0
        self.primed = False

    def prime(self, x: float) -> None:
        """Set the state to the steady state of a constant input ``x`` (output = dc_gain * x)."""
        y = self.dc_gain * x
        # Transposed DF-II at rest with constant x, y:  z2 = b2 x - a2 y ; z1 = b1 x - a1 y + z2
        self.z2 = self.b2 * x - self.a2 * y
        self.z1 = self.b1 * x - self.a1 * y + self.z2
        self.primed = True

    def __call__(self, x: float) -> float:
        """Filter one sample (primes on the first one)."""
        if not self.primed:
            self.prime(x)
        y = self.b0 * x + self.z1
        self.z1 = self.b1 * x - self.a1 * y + self.z2
        self.z2 = self.b2 * x - self.a2 * y
        return y
