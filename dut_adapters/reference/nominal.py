"""The reference DUT's own nominal parameters: what the firmware believes about the plant.

Loaded from ``nominal_params.toml`` beside this module (or another file) and
validated with :mod:`hil_shared.config`.  Values may be plain numbers or
``{value, unit, source}`` tables; a stated unit must equal the declared one.

This module never imports ``plant_emulator``: the DUT knows only the protocol
and these numbers.  The bundled file holds what a firmware team would have:
datasheet and drawing values, set points, estimates, and the shaft's values
identified from recorded runs (:mod:`.identify`); none is read off the plant's
file (``tests/test_nominal_vs_plant.py`` checks that).  A campaign may move them
further through ``overrides`` to test robustness.

:meth:`NominalParams.linear` gives the :class:`~dut_adapters.reference.control.linear_models.LinearParams`
at an operating point, which is how the compensators get their gains.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from hil_shared.config import Key, Schema
from hil_shared.errors import ConfigError
from dut_adapters.reference.control.base import U_MAX_V
from dut_adapters.reference.control.linear_models import LinearParams

DEFAULT_PATH = Path(__file__).with_name("nominal_params.toml")

_POS = 1e-300  # "strictly positive" lower bound

KEYS = (
    # cylinder and fluid (eqs. 21-23)
    Key("cylinder.A1", 4.909e-4, "m^2", "rodless-side piston area", min=_POS),
    Key("cylinder.A2", 3.369e-4, "m^2", "rod-side annulus area", min=_POS),
    Key("cylinder.V1", 4.9545e-5, "m^3", "chamber-1 volume at the operating point (incl. pipes, pump port)", min=_POS),
    Key("cylinder.V2", 4.1845e-5, "m^3", "chamber-2 volume at the operating point (incl. pipes, pump port)", min=_POS),
    Key("cylinder.C_ce", 1e-13, "m^3/(s*Pa)", "cylinder cross-port leakage coefficient", min=0.0),
    Key("fluid.beta_e", 1.2e9, "Pa", "effective bulk modulus", min=_POS),
    # load (eq. 24)
    Key("load.m_t", 25.0, "kg", "total moving mass referred to the piston", min=_POS),
    Key("load.B_p", 2000.0, "N*s/m", "viscous damping of load and cylinder", min=0.0),
    Key("load.K", 5e6, "N/m", "load stiffness (loading rig position servo)", min=_POS),
    # pump (eqs. 6-10)
    Key("pump.D_p", 4.775e-7, "m^3/rad", "gear pump displacement", min=_POS),
    Key("pump.C_ip", 1e-12, "m^3/(s*Pa)", "pump internal (cross-port) leakage coefficient", min=0.0),
    # valves (eqs. 17-20)
    Key("valve.K_axv", 5e-5, "m/V", "spool stroke per command volt (K_a K_xv)", min=_POS),
    Key("valve.omega_v", 942.5, "rad/s", "servo valve natural frequency", min=_POS),
    Key("valve.zeta_v", 0.7, "", "servo valve damping ratio", min=_POS),
    Key("valve.K_d", 7.397e-5, "m^2/(s*Pa^0.5)", "valve flow coefficient K_d = C_d W sqrt(2/rho)", min=_POS),
    Key("supply.p_s", 10e6, "Pa", "valve supply pressure", min=_POS),
    Key("supply.p_0", 0.0, "Pa", "valve return pressure", min=0.0),
    Key("tank.p_tank", 5e5, "Pa", "pressurized tank pressure (low-chamber set point)", min=0.0),
    # motor and drive (eqs. 1-5)
    Key("motor.L", 4e-3, "H", "armature inductance", min=_POS),
    Key("motor.R", 1.2, "ohm", "armature resistance", min=_POS),
    Key("motor.J", 5e-5, "kg*m^2", "rotor + pump inertia", min=_POS),
    Key("motor.B_m", 2e-4, "N*m*s/rad", "motor viscous friction", min=0.0),
    Key("motor.T_c", 0.0, "N*m", "Coulomb torque of motor + pump (identified; no controller cancels it with this number)",
        min=0.0),
    Key("motor.K_c", 0.6, "V*s/rad", "back-EMF constant", min=_POS),
    Key("motor.K_t", 0.6, "N*m/A", "torque constant", min=_POS),
    Key("motor.K_PI", 20.0, "V/A", "current-loop proportional gain", min=_POS),
    Key("motor.K_II", 6000.0, "V/(A*s)", "current-loop integral gain (0: proportional loop as in eq. 5)", min=0.0),
    Key("motor.K_f", 1.0, "", "current feedback gain", min=_POS),
    Key("motor.K_V", 1.0, "A/V", "command volt to current reference", min=_POS),
    # operating point for the linear models (eqs. 26-27)
    Key("op.p1", 2.5e6, "Pa", "chamber-1 operating pressure", min=0.0),
    Key("op.p2", 5e5, "Pa", "chamber-2 operating pressure", min=0.0),
    # sensor calibrations (eq. 25), as the ECU sees the ADC
    Key("sensors.pressure_gain_mV_per_Pa", 4e-4, "mV/Pa", "pressure sensor gain", min=_POS),
    Key("sensors.pressure_offset_mV", 0.0, "mV", "pressure sensor output at 0 Pa"),
    Key("sensors.ptank_gain_mV_per_Pa", 1e-2, "mV/Pa", "tank pressure sensor gain", min=_POS),
    Key("sensors.ptank_offset_mV", 0.0, "mV", "tank pressure sensor output at 0 Pa"),
    Key("sensors.position_gain_mV_per_m", 1e5, "mV/m", "loading-cylinder position sensor gain", min=_POS),
    Key("sensors.position_offset_mV", 5000.0, "mV", "position sensor output at x_L = 0"),
    # controller: pump force loop (PID)
    Key("control.pump.kp", 2e-3, "V/N", "force-loop proportional gain", min=0.0),
    Key("control.pump.ki", 1.4e-2, "V/(N*s)", "force-loop integral gain", min=0.0),
    Key("control.pump.kd", 0.0, "V*s/N", "force-loop derivative gain (on the measurement)", min=0.0),
    Key("control.pump.d_filter_hz", 50.0, "Hz", "force-loop derivative filter corner", min=_POS),
    # controller: valve pressure loops (PID, same gains for both valves)
    Key("control.valve.kp", 1e-7, "V/Pa", "pressure-loop proportional gain", min=0.0),
    Key("control.valve.ki", 1e-5, "V/(Pa*s)", "pressure-loop integral gain", min=0.0),
    Key("control.valve.kd", 0.0, "V*s/Pa", "pressure-loop derivative gain (on the measurement)", min=0.0),
    Key("control.valve.d_filter_hz", 50.0, "Hz", "pressure-loop derivative filter corner", min=_POS),
    # controller: common
    Key("control.aw_gain", 1.0, "", "anti-windup back-calculation gain (times ki / kp)", min=0.0),
    Key("control.blend_band_N", 100.0, "N", "force band over which the high/low chamber roles blend", min=_POS),
    Key("control.p_low_margin_Pa", 0.0, "Pa",
        "low-chamber set point above the tank pressure (keeps the check valves shut; round 3)", min=0.0),
    Key("control.switch_at_equal_low", 0.0, "",
        "1: the chamber roles switch at F = (A1 - A2) p_low, where both chambers sit at p_low; 0: at F = 0",
        min=0.0, max=1.0),
    Key("control.comp_filter_hz", 10.0, "Hz", "bandwidth of the compensators' filtered differentiators", min=_POS),
    Key("control.comp_filter_zeta", 0.7071067811865476, "", "damping of the compensators' 2nd-order filter", min=_POS),
    Key("control.valve_flow_dp_floor_Pa", 3.3e6, "Pa",
        "vlpl+ / fl+: smallest pressure drop the valve flow scheduling assumes (bounds the gain near p_s or p_0)",
        min=1.0),
    Key("control.dob_hz", 20.0, "Hz", "pl+ / vlpl+ / fl+: bandwidth of the shaft disturbance observer's Q filter",
        min=_POS),
    Key("control.dob_limit_Nm", 1.0, "N*m", "pl+ / vlpl+ / fl+: largest shaft torque the observer may cancel",
        min=0.0),
    Key("control.dob_align_hz", 150.0, "Hz",
        "pl+ / vlpl+ / fl+: low pass on the observer's command and speed inputs, equal to the shell's pressure "
        "filter so that all three arrive equally late (0: none)", min=0.0),
    Key("control.u_max_V", U_MAX_V, "V", "command saturation", min=_POS, max=U_MAX_V),
)

SCHEMA = Schema("reference DUT nominal parameters", KEYS)


@dataclass(frozen=True)
class NominalParams:
    """Validated nominal parameters (flat dotted names -> values), attribute-free on purpose.

    Use ``nominal["load.K"]`` to read a value; :meth:`linear` builds the linear
    model parameters.
    """

    values: Mapping[str, Any]
    source: str = "<defaults>"

    def __getitem__(self, name: str) -> Any:
        try:
            return self.values[name]
        except KeyError as err:
            raise ConfigError(f"nominal parameters ({self.source}): no key {name!r}") from err

    def with_overrides(self, overrides: Mapping[str, Any]) -> "NominalParams":
        """A copy with some values replaced (validated)."""
        vals = dict(self.values)
        vals.update(SCHEMA.validate(overrides, "overrides", partial=True))
        return NominalParams(vals, self.source + " + overrides")

    def linear(self, p1_Pa: float | None = None, p2_Pa: float | None = None, *,
               valve1_supplying: bool = True, valve2_supplying: bool = True) -> LinearParams:
        """LinearParams at the operating point (``op.p1``/``op.p2`` unless given)."""
        v = self.values
        return LinearParams(
            A1=v["cylinder.A1"], A2=v["cylinder.A2"], V1=v["cylinder.V1"], V2=v["cylinder.V2"],
            beta_e=v["fluid.beta_e"], m_t=v["load.m_t"], B_p=v["load.B_p"], K=v["load.K"],
            C_ce=v["cylinder.C_ce"], C_ip=v["pump.C_ip"] + v["cylinder.C_ce"], D_p=v["pump.D_p"],
            K_axv=v["valve.K_axv"], omega_v=v["valve.omega_v"], zeta_v=v["valve.zeta_v"], K_d=v["valve.K_d"],
            p_s=v["supply.p_s"], p_0=v["supply.p_0"],
            p1=v["op.p1"] if p1_Pa is None else p1_Pa, p2=v["op.p2"] if p2_Pa is None else p2_Pa,
            L=v["motor.L"], R=v["motor.R"], J=v["motor.J"], K_c=v["motor.K_c"], K_t=v["motor.K_t"],
            K_PI=v["motor.K_PI"], K_f=v["motor.K_f"], K_V=v["motor.K_V"], B_m=v["motor.B_m"], K_II=v["motor.K_II"],
            valve1_supplying=valve1_supplying, valve2_supplying=valve2_supplying,
        )

    # sensor conversions, as the firmware does them (eq. 25)
    def pressure_Pa(self, mV: float) -> float:
        """Pressure from a sensor voltage with the nominal calibration."""
        return (mV - self.values["sensors.pressure_offset_mV"]) / self.values["sensors.pressure_gain_mV_per_Pa"]

    def tank_pressure_Pa(self, mV: float) -> float:
        """Tank pressure from its sensor voltage with the nominal calibration."""
        return (mV - self.values["sensors.ptank_offset_mV"]) / self.values["sensors.ptank_gain_mV_per_Pa"]

    def position_m(self, mV: float) -> float:
        """Loading-cylinder position from its sensor voltage with the nominal calibration."""
        return (mV - self.values["sensors.position_offset_mV"]) / self.values["sensors.position_gain_mV_per_m"]


def load_nominal_params(path: str | os.PathLike | None = None,
                        overrides: Mapping[str, Any] | None = None) -> NominalParams:
    """Load and validate the DUT's nominal parameters.

    ``path`` defaults to the bundled ``nominal_params.toml``; ``overrides`` (flat
    dotted names: the ``nominal_set`` setting) win over the file; the environment changes
    nothing.  Raises ConfigError on an
    unknown key, a wrong unit, a bad value, or an inconsistent set (A2 >= A1).
    """
    p = DEFAULT_PATH if path is None else Path(path)
    values = SCHEMA.load(p, overrides)
    if values["cylinder.A2"] >= values["cylinder.A1"]:
        raise ConfigError(f"{p}: cylinder.A2 ({values['cylinder.A2']:g}) must be smaller than cylinder.A1")
    if values["op.p1"] >= values["supply.p_s"] or values["op.p2"] >= values["supply.p_s"]:
        raise ConfigError(f"{p}: the operating pressures op.p1/op.p2 must be below supply.p_s")
    return NominalParams(values, str(p))
