"""The Bode plot of a run's closed loop (and its disturbance rejection) from ``result.json``'s ``response``.

Magnitude in dB and phase in degrees of T(f) = F / F_ref over the sweep
(:mod:`hil_shared.response`), with the -3 dB bandwidth and the crossover of the
phase-margin estimate marked; beside it, where the condition swept the disturbance,
|force error / disturbance velocity| in dB re 1 N/(m/s).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

from hil_reports.run_plots import pyplot


def bode_figure(response: Mapping[str, Any] | None, out_png: Path, title: str) -> Path | None:
    """Draw the Bode plot to ``out_png``; None when the run has no frequency response to show."""
    resp = response or {}
    freq, dist = resp.get("frequency") or {}, resp.get("disturbance") or {}
    if not freq.get("frequency_Hz") and not dist.get("frequency_Hz"):
        return None
    plt = pyplot()
    cols = (1 if freq.get("frequency_Hz") else 0) + (1 if dist.get("frequency_Hz") else 0)
    fig, axes = plt.subplots(2, cols, figsize=(6.5 * cols, 6.0), squeeze=False, sharex="col")
    col = 0
    if freq.get("frequency_Hz"):
        f, mag, ph = freq["frequency_Hz"], freq["magnitude"], freq["phase_deg"]
        am, ap = axes[0][col], axes[1][col]
        am.semilogx(f, [20 * math.log10(max(m, 1e-12)) for m in mag], "o-", ms=3, label="|F / F_ref|")
        am.axhline(20 * math.log10(max(mag[0], 1e-12)) - 3.0, color="grey", ls=":", lw=1, label="-3 dB")
        bw = freq.get("bandwidth_Hz")
        if bw:
            am.axvline(bw, color="#c62828", ls="--", lw=1, label=f"bandwidth {bw:.2f} Hz")
        am.set_ylabel("magnitude (dB)")
        am.set_title("closed loop T(f) = F / F_ref")
        am.legend(fontsize=8)
        ap.semilogx(f, ph, "o-", ms=3, color="#1565c0")
        pm, fc = freq.get("phase_margin_deg"), freq.get("crossover_Hz")
        if pm is not None and fc:
            ap.axvline(fc, color="#6a1b9a", ls="--", lw=1, label=f"|L| = 1 at {fc:.2f} Hz: PM {pm:.0f} deg")
            ap.legend(fontsize=8)
        ap.set_ylabel("phase (deg)")
        ap.set_xlabel("frequency (Hz)")
        for a in (am, ap):
            a.grid(True, which="both", alpha=0.3)
        col += 1
    if dist.get("frequency_Hz"):
        f, mag, ph = dist["frequency_Hz"], dist["magnitude"], dist["phase_deg"]
        am, ap = axes[0][col], axes[1][col]
        am.semilogx(f, [20 * math.log10(max(m, 1e-12)) for m in mag], "o-", ms=3, color="#ef6c00")
        am.set_ylabel("dB re 1 N/(m/s)")
        am.set_title("disturbance rejection |E / v_L|")
        ap.semilogx(f, ph, "o-", ms=3, color="#ef6c00")
        ap.set_ylabel("phase (deg)")
        ap.set_xlabel("frequency (Hz)")
        for a in (am, ap):
            a.grid(True, which="both", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
