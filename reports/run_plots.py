"""The single-run figure (matplotlib, Agg, PNG): :func:`run_figure`.

Five panels on one time axis, read top to bottom in a few seconds:

1. force reference and force;
2. force error F_ref - F, the metrics window shaded, the run's force-error limits drawn;
3. chamber pressures p1, p2 with the sensors' full scale, the relief setting and
   any pressure limits;
4. the three commands as applied, the +-10 V saturation drawn and saturated samples marked;
5. the disturbance: loading-cylinder position x_L and its reference.

Events (DUT state changes, injected faults, safe stops) are vertical lines through
every panel, labelled in the top one; faults and stops in red.  The title carries
the run's outcome, and a failed or errored run's title and frame are red.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Sequence


from hil_reports.run_series import COMMAND_LIMIT_V, COMMANDS, RunSeries

OUTCOME_COLOURS = {"pass": "#2a7a2a", "fail": "#c62828", "error": "#8e24aa"}
_MAX_POINTS = 6000


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def thin(n: int) -> slice:
    return slice(None, None, max(1, n // _MAX_POINTS))


def limit_value(measurements: Sequence[Any], name: str) -> tuple[str, float] | None:
    """``(op, value)`` of a measurement's limit (``"<= 300"``), or None when it is not judged."""
    for m in measurements or ():
        if getattr(m, "name", None) == name and getattr(m, "limit", None):
            hit = re.match(r"^\s*(<=|>=|==|<|>)\s*(\S+)\s*$", m.limit)
            if hit:
                try:
                    return hit.group(1), float(hit.group(2))
                except ValueError:
                    return None
    return None


def draw_events(axes, series: RunSeries, label_ax=None) -> None:
    """Vertical lines at the run's events through every axis; labels in ``label_ax``."""
    for t, text, is_fault in series.events:
        colour = "#c62828" if is_fault else "#777777"
        for ax in axes:
            ax.axvline(t, color=colour, lw=1.0, ls="-" if is_fault else ":", alpha=0.8, zorder=1)
        if label_ax is not None:
            right = series.duration_s > 0 and t > 0.6 * series.duration_s  # label on the side with room
            label_ax.annotate(text, (t, 1.0), xycoords=("data", "axes fraction"), xytext=(-3 if right else 3, -3),
                              textcoords="offset points", fontsize=7, color=colour, va="top",
                              ha="right" if right else "left")


def shade_window(ax, series: RunSeries, label: bool = False) -> None:
    """Grey out the settle time before the metrics window (the window is where the figures are taken)."""
    if series.window_from_s > 0:
        ax.axvspan(0.0, series.window_from_s, color="#000000", alpha=0.07, lw=0,
                   label="before the metrics window" if label else None)


def run_figure(series: RunSeries, result: Any, out_png: Path, title: str) -> Path:
    """Write the five-panel figure of one run; ``result`` is its :class:`~hil_shared.documents.RunResult`."""
    plt = pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(11, 12.5), sharex=True,
                             gridspec_kw={"height_ratios": [1.2, 1.0, 1.0, 1.0, 0.8]})
    ax_f, ax_e, ax_p, ax_c, ax_x = axes
    ms = list(getattr(result, "measurements", []) or [])
    k = thin(len(series.t_s))
    t = series.t_s[k]

    ax_f.plot(t, series.force_ref_N[k], color="black", ls="--", lw=1.2, label="F_ref")
    ax_f.plot(t, series.force_N[k], color="#1565c0", lw=1.0, label="F (true)")
    ax_f.set_ylabel("force (N)")

    shade_window(ax_e, series, label=True)
    ax_e.plot(t, series.error_N[k], color="#1565c0", lw=0.9, label="F_ref - F")
    ax_e.axhline(0.0, color="black", lw=0.5)
    for name, style, text in (("max_force_error_N", "--", "max limit"), ("rms_force_error_N", ":", "rms limit"),
                              ("mean_force_error_N", "-.", "mean limit")):
        lim = limit_value(ms, name)
        if lim is not None and lim[0] in ("<=", "<"):
            ax_e.axhline(lim[1], color="#c62828", ls=style, lw=1.0, label=f"{text} +-{lim[1]:g} N")
            ax_e.axhline(-lim[1], color="#c62828", ls=style, lw=1.0)
    fe = getattr(result, "force_error", None)
    figures = [f"{label} {value:.1f} N" for label, value in
               (("max", getattr(fe, "max_N", None)), ("mean", getattr(fe, "mean_N", None)),
                ("rms", getattr(fe, "rms_N", None))) if value is not None]
    if figures:  # a result may lack some (an errored run, a result written by hand)
        ax_e.set_title(f"force error over the metrics window (t >= {series.window_from_s:g} s): " + ", ".join(figures),
                       fontsize=9, loc="left")
    ax_e.set_ylabel("F_ref - F (N)")

    tp = series.t_truth_s[thin(len(series.t_truth_s))]
    for arr, name, colour in ((series.p1_Pa, "p1", "#d84315"), (series.p2_Pa, "p2", "#00838f")):
        if arr is not None:
            ax_p.plot(tp, arr[thin(len(arr))] * 1e-5, color=colour, lw=1.0, label=name)
    if series.sensor_full_scale_Pa is not None:
        ax_p.axhline(series.sensor_full_scale_Pa * 1e-5, color="#6d4c41", ls="--", lw=1.0,
                     label=f"sensor full scale {series.sensor_full_scale_Pa * 1e-5:.0f} bar")
    if series.relief_Pa is not None:
        ax_p.axhline(series.relief_Pa * 1e-5, color="#c62828", ls="-.", lw=1.0,
                     label=f"relief {series.relief_Pa * 1e-5:.0f} bar")
    for name in ("pressure_min_Pa", "pressure_max_Pa"):
        lim = limit_value(ms, name)
        if lim is not None:
            ax_p.axhline(lim[1] * 1e-5, color="#c62828", ls=":", lw=1.0, label=f"limit {name} {lim[0]} {lim[1]:g} Pa")
    ax_p.set_ylabel("pressure (bar)")

    tc = series.t_command_s[thin(len(series.t_command_s))]
    colours = {"drive_V": "#1565c0", "valve1_V": "#d84315", "valve2_V": "#00838f"}
    for name in COMMANDS:
        v = series.commands_V.get(name)
        if v is None:
            continue
        ax_c.plot(tc, v[thin(len(v))], lw=0.9, color=colours[name], label=name[:-2])
        sat = series.saturated(name)
        if sat.any():
            ax_c.plot(series.t_command_s[sat], v[sat], ls="none", marker="|", ms=7, color="#c62828")
    ax_c.axhline(COMMAND_LIMIT_V, color="#c62828", ls="--", lw=0.9, label="saturation +-10 V")
    ax_c.axhline(-COMMAND_LIMIT_V, color="#c62828", ls="--", lw=0.9)
    n_sat = {n[:-2]: int(series.saturated(n).sum()) for n in COMMANDS if n in series.commands_V}
    ax_c.set_title("commands as applied; saturated samples: "
                   + ", ".join(f"{n} {c}" for n, c in n_sat.items()), fontsize=9, loc="left")
    ax_c.set_ylim(-COMMAND_LIMIT_V * 1.15, COMMAND_LIMIT_V * 1.15)
    ax_c.set_ylabel("command (V)")

    if series.x_L_ref_m is not None and len(series.t_setpoint_s):
        ts = series.t_setpoint_s[thin(len(series.t_setpoint_s))]
        ax_x.plot(ts, series.x_L_ref_m[thin(len(series.x_L_ref_m))] * 1e3, color="black", ls="--", lw=1.0,
                  label="x_L reference")
    if series.x_L_m is not None:
        ax_x.plot(tp, series.x_L_m[thin(len(series.x_L_m))] * 1e3, color="#6a1b9a", lw=1.0, label="x_L")
    ax_x.set_ylabel("disturbance x_L (mm)")
    ax_x.set_xlabel("time (s, simulated)")

    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7.5, frameon=False, borderaxespad=0)
    draw_events(axes, series, label_ax=ax_f)
    outcome = str(getattr(result, "outcome", "?"))
    colour = OUTCOME_COLOURS.get(outcome, "black")
    reason = getattr(result, "reason", None)
    fig.suptitle(fitted_title(fig, f"{title}: {outcome.upper()}" + (f" ({reason})" if reason and outcome != "pass"
                                                                     else ""), 12),
                 color=colour, fontsize=12, x=0.01, ha="left")
    if outcome != "pass":
        for ax in axes:
            for spine in ax.spines.values():
                spine.set_edgecolor(colour)
                spine.set_linewidth(1.5)
    ax_x.set_xlim(0.0, max(series.duration_s, 1e-3))
    fig.tight_layout(rect=(0, 0, 1, 0.975))
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png


def fitted_title(fig, text: str, fontsize: float) -> str:
    """``text`` wrapped onto lines that fit the figure's width (a long failure reason ran off the PNG)."""
    import textwrap

    chars = int(fig.get_size_inches()[0] * 72 / (fontsize * 0.55))  # ~0.55 em per character
    return textwrap.fill(text, width=max(30, chars))
