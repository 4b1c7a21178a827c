"""Identify the reference DUT's uncertain nominal parameters from recorded runs.

    python -m dut_adapters.reference.identify RUN_DIR [RUN_DIR ...] [--nominal FILE] [--out FILE]

What a firmware team can measure is all this uses: the sensor voltages the ECU read
(chamber pressures, motor encoder speed), the commands it sent (drive voltage) and
its own datasheet values (``K_t``, ``K_V``, ``D_p``, the sensor calibrations).  It
never reads the plant's true states or its parameter file (and does not import the
plant emulator).

Method: least squares on the torque balance of the motor + pump shaft (eq. 4 with
the pump's load torque and a Coulomb friction term)::

    K_V K_t U(t) - D_p (p1 - p2)(t) = J_eff dw/dt + B w + T_c sign(w)

* ``U`` is the drive command applied over each control period, ``p1``, ``p2`` the
  chamber pressures from the sensor voltages through the nominal calibration,
  ``w`` the encoder speed (the count difference over one period, so it belongs to
  the middle of that period); everything is put on that mid-period grid and
  low-passed with the same zero-phase Butterworth filter (``cutoff_Hz``) before
  ``dw/dt`` is taken by central differences;
* only samples where the shaft slides (``|w| > w_min``) and the drive command is
  not saturated enter the fit (stuck or nearly stuck, the friction is not
  ``T_c sign(w)``);
* ``J_eff`` is what the drive's command sees: the rotor plus the current loop's
  apparent inertia ``K_c K_t / K_II`` (the back-EMF the current integrator has to
  catch up with, docs/model.md).  The nominal ``motor.J`` is ``J_eff`` minus that
  term, because the controllers' linear model adds it back from ``K_II``;
* standard errors come from the residual variance and ``(X^T X)^-1``, inflated by
  ``sqrt(n / n_eff)`` for the correlation the low-pass puts between neighbouring
  samples (``n_eff`` = samples per filter time constant), so they are honest
  rather than flattering.

The fit is reported with its standard errors and residual; ``--out`` writes a
complete nominal file (the given one with the identified keys replaced and their
source saying how they were found).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from hil_shared.errors import ConfigError, HilError
from hil_shared.rundir import RECORDING

#: Keys this identification sets in the nominal file.
IDENTIFIED_KEYS = ("motor.J", "motor.B_m", "motor.T_c")

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class RotorSignals:
    """One run's measured signals on the mid-period grid (SI units), as the identification uses them."""

    t_s: np.ndarray
    drive_V: np.ndarray  # command applied over the period
    dp_Pa: np.ndarray  # p1 - p2 from the pressure sensors
    speed_rad_s: np.ndarray  # encoder speed of the period

    @property
    def period_s(self) -> float:
        return float(np.median(np.diff(self.t_s))) if self.t_s.size > 1 else float("nan")


@dataclass(frozen=True)
class RotorFit:
    """Least-squares estimate of the shaft's ``J_eff``, ``B``, ``T_c`` with standard errors."""

    J_eff: float
    B: float
    T_c: float
    J_eff_se: float
    B_se: float
    T_c_se: float
    n: int
    n_eff: float
    rms_residual_Nm: float
    r2: float
    w_min_rad_s: float
    cutoff_Hz: float

    def rows(self) -> list[tuple[str, float, float, str]]:
        return [("J_eff", self.J_eff, self.J_eff_se, "kg*m^2"), ("B", self.B, self.B_se, "N*m*s/rad"),
                ("T_c", self.T_c, self.T_c_se, "N*m")]


def _zero_phase_lowpass(x: np.ndarray, cutoff_Hz: float, period_s: float) -> np.ndarray:
    from scipy.signal import butter, filtfilt

    b, a = butter(2, cutoff_Hz * 2.0 * period_s)
    return filtfilt(b, a, x)


def rotor_signals(t_s: np.ndarray, drive_V: np.ndarray, p1_Pa: np.ndarray, p2_Pa: np.ndarray,
                  speed_rad_s: np.ndarray) -> RotorSignals:
    """Put one run's per-step signals on the mid-period grid.

    Inputs are indexed by control step n: ``p*_Pa[n]`` and ``speed_rad_s[n]`` are what
    the DUT read at ``t_n`` (the speed is the count difference over ``[t_{n-1}, t_n]``),
    ``drive_V[n]`` the command applied over ``[t_n, t_{n+1}]``.  On the grid
    ``t_n - T/2`` (n >= 1) the applied command is ``drive_V[n-1]``, the pressure the mean
    of steps n-1 and n, the speed ``speed_rad_s[n]``.
    """
    t = np.asarray(t_s, float)
    arrays = [np.asarray(a, float) for a in (drive_V, p1_Pa, p2_Pa, speed_rad_s)]
    if any(a.shape != t.shape for a in arrays) or t.size < 10:
        raise ConfigError(f"identification: signals must be 1-d arrays of one length >= 10, got {[a.shape for a in arrays]}")
    u, p1, p2, w = arrays
    dp = p1 - p2
    return RotorSignals(t_s=0.5 * (t[1:] + t[:-1]), drive_V=u[:-1], dp_Pa=0.5 * (dp[1:] + dp[:-1]), speed_rad_s=w[1:])


def identify_rotor(runs: Sequence[RotorSignals], *, K_V: float, K_t: float, D_p: float, w_min_rad_s: float = 3.0,
                   cutoff_Hz: float = 25.0, u_sat_V: float = 9.9, skip_s: float = 0.5) -> RotorFit:
    """Fit ``J_eff``, ``B``, ``T_c`` of the shaft over one or more runs (see the module docstring).

    ``skip_s`` drops the start of each run (references fade in); the filter's edges
    (one time constant) are dropped too.
    """
    X_parts, y_parts = [], []
    n_eff_total = 0.0
    for run in runs:
        T = run.period_s
        if not (T > 0.0 and math.isfinite(T)):
            raise ConfigError("identification: a run has no usable time base")
        lp = lambda x: _zero_phase_lowpass(x, cutoff_Hz, T)  # noqa: E731
        w = lp(run.speed_rad_s)
        torque = lp(K_V * K_t * run.drive_V - D_p * run.dp_Pa)
        wdot = np.gradient(w, T)
        edge = int(math.ceil(1.0 / (2.0 * math.pi * cutoff_Hz) / T)) + 2
        keep = np.zeros(w.size, bool)
        keep[edge:-edge] = True
        keep &= run.t_s >= run.t_s[0] + skip_s
        keep &= np.abs(run.speed_rad_s) > w_min_rad_s
        keep &= np.abs(w) > w_min_rad_s
        keep &= np.abs(run.drive_V) < u_sat_V
        if np.count_nonzero(keep) < 10:
            continue
        X_parts.append(np.column_stack([wdot[keep], w[keep], np.sign(w[keep])]))
        y_parts.append(torque[keep])
        n_eff_total += np.count_nonzero(keep) * T * 2.0 * math.pi * cutoff_Hz
    if not X_parts:
        raise ConfigError(f"identification: no samples with the shaft sliding (|w| > {w_min_rad_s} rad/s) in the runs given")
    X = np.vstack(X_parts)
    y = np.concatenate(y_parts)
    n = y.size
    if n < 30:
        raise ConfigError(f"identification: only {n} usable samples (shaft sliding, drive not saturated); need 30")
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    dof = max(n - 3, 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    inflate = math.sqrt(max(n / max(n_eff_total, 1.0), 1.0))
    se = np.sqrt(np.diag(cov)) * inflate
    ss_tot = float(((y - y.mean()) ** 2).sum())
    return RotorFit(J_eff=float(coef[0]), B=float(coef[1]), T_c=float(coef[2]),
                    J_eff_se=float(se[0]), B_se=float(se[1]), T_c_se=float(se[2]), n=n, n_eff=n_eff_total,
                    rms_residual_Nm=math.sqrt(s2), r2=1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else float("nan"),
                    w_min_rad_s=w_min_rad_s, cutoff_Hz=cutoff_Hz)


def current_loop_apparent_inertia(nominal) -> float:
    """``K_c K_t / K_II``: the inertia the drive's current integrator adds at low frequency (0 without one)."""
    k_ii = nominal["motor.K_II"]
    return nominal["motor.K_c"] * nominal["motor.K_t"] / k_ii if k_ii > 0.0 else 0.0


def nominal_updates(fit: RotorFit, nominal, what: str) -> dict[str, dict]:
    """The identified nominal entries ``{key: {value, unit, source}}`` (``what`` names the recordings)."""
    j_app = current_loop_apparent_inertia(nominal)
    J = fit.J_eff - j_app
    if not (J > 0.0 and fit.B >= 0.0 and fit.T_c >= 0.0):
        raise ConfigError(
            f"identification gave a non-physical shaft: J_eff = {fit.J_eff:.3g} kg m^2 (current loop adds {j_app:.3g}), "
            f"B = {fit.B:.3g} N m s/rad, T_c = {fit.T_c:.3g} N m; the runs do not excite the shaft enough")
    how = (f"identified from {what}: least squares on K_V K_t U - D_p dp = J_eff dw/dt + B w + T_c sign(w), "
           f"{fit.n} samples with |w| > {fit.w_min_rad_s:g} rad/s, {fit.cutoff_Hz:g} Hz zero-phase low-pass; "
           f"residual {fit.rms_residual_Nm:.3g} N m rms, R^2 {fit.r2:.3f}")
    return {
        "motor.J": {"value": J, "unit": "kg*m^2",
                    "source": f"{how}; J_eff = {fit.J_eff:.4g} +- {fit.J_eff_se:.2g} (1 sigma) minus the current "
                              f"loop's K_c K_t / K_II = {j_app:.3g}"},
        "motor.B_m": {"value": fit.B, "unit": "N*m*s/rad", "source": f"{how}; +- {fit.B_se:.2g} (1 sigma)"},
        "motor.T_c": {"value": fit.T_c, "unit": "N*m", "source": f"{how}; +- {fit.T_c_se:.2g} (1 sigma)"},
    }


# ------------------------------------------------------------------ recordings
def signals_from_recording(path: str | Path, nominal) -> RotorSignals:
    """The identification's signals from one ``recording.mcap`` (sensor voltages and commands only)."""
    from hil_shared.recording import read_recording

    from .calibration import Calibration

    rec = read_recording(path)
    sens, cmd = rec.sensors, rec.command
    if sens.n_rows < 10 or cmd.n_rows < 10:
        raise ConfigError(f"{path}: the recording holds {sens.n_rows} sensor and {cmd.n_rows} command rows; need more")
    # match command rows to sensor rows by step (the plant records both for every step it ran)
    steps = np.intersect1d(sens["step"], cmd["step"])
    si = np.searchsorted(sens["step"], steps)
    ci = np.searchsorted(cmd["step"], steps)
    if steps.size < 10 or np.any(np.diff(steps) != 1):
        raise ConfigError(f"{path}: sensor and command rows do not cover one contiguous run of steps")
    cal = Calibration.from_nominal(nominal)
    to_pa = np.vectorize(cal.pressure.to_si, otypes=[float])
    return rotor_signals(sens["t_s"][si], cmd["drive_V"][ci], to_pa(sens["p1_mV"][si]), to_pa(sens["p2_mV"][si]),
                         sens["motor_speed_rpm"][si] * RPM_TO_RAD_S)


def _recording_of(run_dir: str | Path) -> Path:
    p = Path(run_dir)
    rec = p / RECORDING if p.is_dir() else p
    if not rec.exists():
        raise ConfigError(f"{run_dir}: no recording.mcap (run with recording on: hil run ... writes RUN_DIR/recording.mcap)")
    return rec


def identify_from_runs(run_dirs: Iterable[str | Path], nominal, **kw) -> RotorFit:
    """:func:`identify_rotor` over the recordings of ``run_dirs`` with the nominal datasheet constants."""
    runs = [signals_from_recording(_recording_of(d), nominal) for d in run_dirs]
    return identify_rotor(runs, K_V=nominal["motor.K_V"], K_t=nominal["motor.K_t"], D_p=nominal["pump.D_p"], **kw)


def write_nominal_file(base_path: str | Path, updates: Mapping[str, Mapping], out: str | Path) -> None:
    """Copy the nominal TOML at ``base_path`` to ``out`` with the entries of ``updates`` replaced."""
    from .nominal import SCHEMA

    text = Path(base_path).read_text()
    lines = text.splitlines()
    table = None
    done = set()
    for i, line in enumerate(lines):
        s = line.strip()
        if s.startswith("[") and s.endswith("]"):
            table = s[1:-1].strip()
            continue
        if table is None or "=" not in s or s.startswith("#"):
            continue
        key = f"{table}.{s.split('=', 1)[0].strip()}"
        if key in updates:
            e = updates[key]
            unit = e.get("unit", SCHEMA[key].unit)
            source = str(e["source"]).replace("\\", "/").replace('"', "'")
            lines[i] = f'{key.rsplit(".", 1)[1]} = {{ value = {float(e["value"])!r}, unit = "{unit}", source = "{source}" }}'
            done.add(key)
    missing = set(updates) - done
    if missing:
        raise ConfigError(f"{base_path}: keys {', '.join(sorted(missing))} not found to replace")
    Path(out).write_text("\n".join(lines) + "\n")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m dut_adapters.reference.identify",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories (or recording.mcap files)")
    p.add_argument("--nominal", metavar="FILE", default=None, help="nominal file to start from (default: the bundled one)")
    p.add_argument("--out", metavar="FILE", default=None, help="write the nominal file with the identified values here")
    p.add_argument("--w-min", type=float, default=3.0, help="least shaft speed of a sample, rad/s (default 3)")
    p.add_argument("--cutoff-hz", type=float, default=25.0, help="zero-phase low-pass of all signals, Hz (default 25)")
    return p


def main(argv: list[str] | None = None) -> int:
    from .nominal import DEFAULT_PATH, load_nominal_params

    a = _parser().parse_args(argv)
    try:
        nominal = load_nominal_params(a.nominal)
        fit = identify_from_runs(a.run_dirs, nominal, w_min_rad_s=a.w_min, cutoff_Hz=a.cutoff_hz)
        what = ", ".join(Path(d).name for d in a.run_dirs)
        updates = nominal_updates(fit, nominal, f"recordings {what}")
    except HilError as err:
        print(f"identify: {err}", file=sys.stderr)
        return 2
    print(f"shaft torque balance over {fit.n} samples (n_eff {fit.n_eff:.0f}), residual {fit.rms_residual_Nm:.4g} N m rms, "
          f"R^2 {fit.r2:.4f}")
    for name, value, se, unit in fit.rows():
        print(f"  {name:6s} = {value:.5g} +- {se:.2g} {unit} (1 sigma)")
    print(f"  current loop K_c K_t / K_II = {current_loop_apparent_inertia(nominal):.4g} kg*m^2 -> motor.J = "
          f"{updates['motor.J']['value']:.5g}")
    for k in IDENTIFIED_KEYS:
        print(f"  {k}: nominal {nominal[k]:.5g} -> identified {updates[k]['value']:.5g}")
    if a.out:
        write_nominal_file(a.nominal or DEFAULT_PATH, updates, a.out)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
