"""Plant parameters: declared keys, the shipped default file, validated loading.

Every parameter of the PCDS model (paper Section III, eqs. 1-25), of the loading
rig and of the sensors is declared once in :data:`PLANT_SCHEMA` with its SI
unit, allowed range and a one-line description.  The *values* and their
*sources* live in ``default_params.toml`` beside this module (format of
:mod:`hil_shared.config`: ``key = { value = ..., unit = "...", source = "..." }``,
TOML sub-tables become dotted names such as ``pump.D_p``).

:func:`load_plant_params` layers, lowest first: the shipped file (which must
define every key), an optional user file (may define only some keys),
explicit ``overrides`` (the run's ``plant_set`` setting).  The environment changes
nothing (issue 19: every knob is a declared setting, recorded in ``run_spec.json``).
Cross-checks between keys (A2 < A1, relief above tank, ...) follow; any error
is a :class:`~hil_shared.errors.ConfigError` naming file, key and what is allowed.

Uncertainty bands: an entry of a physically uncertain parameter also states where
the real rig's value may lie, ``band = [lo, hi]`` in the key's unit (optionally
``band_log = true`` to draw it log-uniformly, for leakages spanning decades).  The
band must contain the value and lie inside the key's allowed range; a band is
validated when its file is read and kept in :attr:`PlantParams.bands`.  Campaigns
draw plant variants from them (:mod:`plant_emulator.model.uncertainty`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from hil_shared.config import Key, Schema, read_toml_flat
from hil_shared.errors import ConfigError

DEFAULT_PARAMS_PATH = Path(__file__).with_name("default_params.toml")
RIGS_PATH = Path(__file__).with_name("rigs.toml")
#: the rig of the shipped parameter file alone
DEFAULT_RIG = "default"

_M3SPA = "m^3/(s*Pa)"
_BAND_FIELDS = ("band", "band_log")


def _k(name: str, unit: str, lo: float | None, hi: float | None, desc: str, typ: type = float) -> Key:
    # Values come from the shipped TOML file; the schema only declares unit, range, meaning.
    return Key(name=name, default=None, unit=unit, description=desc, min=lo, max=hi, type=typ)


PLANT_SCHEMA = Schema(
    name="plant parameters",
    keys=(
        # fluid
        _k("fluid.beta_e", "Pa", 1e8, 3e9, "effective bulk modulus of oil + hoses (eqs. 21-22 beta_e)"),
        _k("fluid.rho", "kg/m^3", 600.0, 1200.0, "oil density (eq. 20 rho)"),
        _k("fluid.p_atm", "Pa", 5e4, 1.2e5, "ambient pressure; gauge + p_atm = absolute"),
        _k("fluid.p_cav_abs", "Pa", 0.0, 5e4, "cavitation floor, absolute pressure"),
        _k("fluid.p_cav_knee", "Pa", 1e2, 1e5, "smoothing width of the cavitation floor"),
        # servo motor and drive (eqs. 1-5)
        _k("motor.Kt", "N*m/A", 0.05, 5.0, "torque constant (eq. 3 K_t)"),
        _k("motor.Ke", "V*s/rad", 0.05, 5.0, "back-EMF constant (eq. 2 K_c)"),
        _k("motor.R", "ohm", 0.01, 50.0, "armature resistance (eq. 1 R)"),
        _k("motor.L", "H", 1e-5, 0.1, "armature inductance (eq. 1 L)"),
        _k("motor.J", "kg*m^2", 1e-5, 0.1, "inertia of motor + pump on the shaft (eq. 4 J)"),
        _k("motor.B", "N*m*s/rad", 0.0, 0.1, "viscous friction of motor and pump (eq. 4 B_p)"),
        _k("motor.T_c", "N*m", 0.0, 5.0, "Coulomb friction torque of motor bearings, shaft seal and pump on the shaft (added to eq. 4)"),
        _k("motor.T_s", "N*m", 0.0, 5.0, "static (breakaway) friction torque of the shaft at zero load pressure, >= T_c"),
        _k("motor.w_s", "rad/s", 0.01, 100.0, "Stribeck speed of the shaft friction (friction falls from T_s to T_c)"),
        _k("motor.sigma0", "N*m/rad", 1.0, 1e5, "LuGre bristle stiffness of the shaft contacts (pre-sliding angle T_s / sigma0)"),
        _k("motor.i_max", "A", 0.1, 200.0, "drive current limit"),
        _k("motor.U_bus", "V", 12.0, 1000.0, "drive DC bus voltage (armature voltage limit)"),
        _k("motor.w_max", "rad/s", 1.0, 2000.0, "drive speed limit"),
        _k("motor.w_band", "rad/s", 0.1, 500.0, "width of the speed-limit current ramp"),
        _k("drive.K_V", "A/V", 0.01, 100.0, "current reference per command volt (eq. 5 K_V)"),
        _k("drive.Kp_i", "V/A", 0.0, 1e4, "current loop PI proportional gain (eq. 5 K_PI)"),
        _k("drive.Ki_i", "V/(A*s)", 0.0, 1e7, "current loop PI integral gain (eq. 5 K_PI)"),
        _k("encoder.counts_per_rev", "", 16, 2**24, "motor encoder resolution", int),
        # gear pump (eqs. 6-10)
        _k("pump.D_p", "m^3/rad", 1e-9, 2e-6, "pump displacement per radian (eqs. 6-7 D_p)"),
        _k("pump.K_ip", _M3SPA, 0.0, 1e-10, "internal leakage coefficient (eq. 8 K_ip)"),
        _k("pump.K_ep", _M3SPA, 0.0, 1e-10, "external leakage coefficient per port (eqs. 9-10 K_im)"),
        _k("pump.C_f", "", 0.0, 0.5, "pressure-dependent Coulomb torque loss of the pump, C_f D_p |p1 - p2| (Wilson's model)"),
        _k("pump.V_P", "m^3", 0.0, 1e-3, "pump cavity volume per side (eq. 23 V_P1, V_P2)"),
        # asymmetric cylinder (eqs. 21-24)
        _k("cylinder.A1", "m^2", 1e-5, 1e-2, "rodless chamber piston area (eq. 21 A_1)"),
        _k("cylinder.A2", "m^2", 1e-6, 1e-2, "rod chamber annulus area (eq. 22 A_2)"),
        _k("cylinder.stroke", "m", 0.01, 1.0, "total stroke L, piston centred at x_p = 0 (eq. 23 L, L_0 = L/2)"),
        _k("cylinder.V_g1", "m^3", 1e-7, 1e-2, "pipe volume on the rodless side (eq. 23 V_g1)"),
        _k("cylinder.V_g2", "m^3", 1e-7, 1e-2, "pipe volume on the rod side (eq. 23 V_g2)"),
        _k("cylinder.C_im", _M3SPA, 0.0, 1e-10, "internal cross-piston leakage (eqs. 21-22 C_im)"),
        _k("cylinder.p_relief", "Pa", 1e5, 6e7, "relief setting, each chamber to return"),
        _k("cylinder.K_relief", _M3SPA, 1e-13, 1e-8, "relief flow per pascal above the setting"),
        # mechanics (eq. 24)
        _k("mass.m_t", "kg", 0.1, 1e4, "mass on the PCDS piston incl. the mass block (eq. 24 m_t)"),
        _k("mass.K", "N/m", 1e3, 1e10, "stiffness of the link PCDS piston - loading piston (eq. 24 K)"),
        _k("mass.B_p", "N*s/m", 0.0, 1e6, "damping of that link (eq. 24 B_p)"),
        _k("mass.B_c", "N*s/m", 0.0, 1e5, "viscous friction of the PCDS piston"),
        _k("mass.F_f", "N", 0.0, 1e4, "Coulomb friction of the PCDS piston seals (eq. 24 F_f)"),
        _k("mass.F_s", "N", 0.0, 1e4, "static (breakaway) friction of the PCDS piston seals, >= F_f"),
        _k("mass.v_s", "m/s", 1e-5, 0.1, "Stribeck velocity of the seal friction (PCDS and loading cylinder)"),
        _k("mass.sigma0", "N/m", 1e3, 1e8, "LuGre bristle stiffness of the seals (pre-sliding displacement F_s / sigma0)"),
        _k("friction.rate_max", "1/s", 1e2, 1e6, "largest relaxation rate of the LuGre bristle states (integration bound)"),
        _k("endstop.k", "N/m", 1e5, 1e10, "end stop contact stiffness"),
        _k("endstop.c", "N*s/m", 0.0, 1e7, "end stop contact damping"),
        # pressurized tank (eq. 16) and check valves (eqs. 11-15)
        _k("tank.p_set", "Pa", 0.0, 5e6, "tank pressure held by the filling pump; gas charge at V_gas0 (eq. 16 P_gp)"),
        _k("tank.V_gas0", "m^3", 1e-6, 0.1, "gas volume at p_set (eq. 16 V_gv)"),
        _k("tank.kappa", "", 1.0, 1.4, "polytropic index of the gas (eq. 16 k)"),
        _k("tank.K_fill", _M3SPA, 0.0, 1e-6, "filling pump regulator gain"),
        _k("tank.Q_fill_max", "m^3/s", 0.0, 1e-2, "filling pump capacity"),
        _k("tank.regulated", "", 0.0, 1.0, "1: the tank pressure is held at p_set whatever is drawn (the paper's rig, "
           "Section II: sensor 16.3 and the filling pump keep it at 5 bar); 0: gas accumulator refilled by the "
           "filling pump (eq. 16)"),
        _k("check_valve.K_cv", "m^3/(s*Pa^0.5)", 0.0, 1e-4, "check valve flow coefficient (eqs. 14-15 K_cp)"),
        _k("check_valve.p_crack", "Pa", 0.0, 5e5, "check valve cracking pressure"),
        _k("check_valve.p_cr", "Pa", 1e2, 1e6, "laminar transition pressure of the check valve"),
        # bypass servo valves (eqs. 17-20)
        _k("valve.omega", "rad/s", 10.0, 1e4, "servo valve natural frequency (eq. 17 omega)"),
        _k("valve.zeta", "", 0.05, 2.0, "servo valve damping ratio (eq. 17 zeta)"),
        _k("valve.x_max", "m", 1e-5, 1e-2, "spool stroke; full command = full stroke (eq. 17 K_a K_xv)"),
        _k("valve.Cd", "", 0.3, 1.0, "orifice discharge coefficient (eq. 20 C_d)"),
        _k("valve.W", "m", 1e-5, 0.1, "area gradient of the metering edge (eq. 20 W)"),
        _k("valve.p_s", "Pa", 1e5, 4e7, "valve supply pressure (eqs. 18-19 p_s)"),
        _k("valve.p_0", "Pa", -1e5, 1e6, "return pressure (eqs. 18-19 p_0)"),
        _k("valve.p_cr", "Pa", 1e2, 1e6, "laminar transition pressure of the spool orifices"),
        _k("valve.x_null", "m", 0.0, 1e-4, "null leakage of each metering land, as an equivalent opening at centred spool"),
        _k("valve.supply_land", "", 0.0, 1.0, "1: the bypass valves supply from p_s and drain to p_0 (eqs. 18-19); "
           "0: drain only, the supply land blocked (the paper's rig, Sec. V-B-1)"),
        # loading rig (Fig. 16; not written out in the paper)
        _k("loading.m_L", "kg", 0.1, 1e3, "moving mass of the loading piston and rod"),
        _k("loading.B_c", "N*s/m", 0.0, 1e5, "viscous friction of the loading piston"),
        _k("loading.F_f", "N", 0.0, 1e4, "Coulomb friction of the loading piston"),
        _k("loading.F_s", "N", 0.0, 1e4, "static (breakaway) friction of the loading piston, >= loading.F_f"),
        _k("loading.V_dead", "m^3", 1e-7, 1e-2, "dead volume per loading chamber"),
        _k("loading.C_im", _M3SPA, 0.0, 1e-10, "cross-piston leakage of the loading cylinder"),
        _k("loading.p_s", "Pa", 1e5, 4e7, "loading rig supply pressure"),
        _k("loading.p_relief", "Pa", 1e5, 6e7, "loading chamber relief setting"),
        _k("loading.omega", "rad/s", 10.0, 1e4, "loading servo valve natural frequency"),
        _k("loading.zeta", "", 0.05, 2.0, "loading servo valve damping ratio"),
        _k("loading.x_max", "m", 1e-5, 1e-2, "loading spool stroke"),
        _k("loading.W", "m", 1e-5, 0.5, "loading valve area gradient"),
        _k("loading.Kp", "V/m", 0.0, 1e6, "rig position loop proportional gain"),
        _k("loading.Ki", "V/(m*s)", 0.0, 1e8, "rig position loop integral gain"),
        _k("loading.Kff", "V/(m/s)", 0.0, 1e4, "rig position loop velocity feedforward"),
        # sensors (eq. 25) and ADC
        _k("sensors.p_gain", "mV/Pa", 1e-6, 1.0, "chamber pressure sensor gain (eq. 25 K_ps)"),
        _k("sensors.p_offset", "mV", -1e4, 1e4, "chamber pressure sensor offset"),
        _k("sensors.p_noise", "mV", 0.0, 1e3, "chamber pressure sensor noise, 1 sigma"),
        _k("sensors.ptank_gain", "mV/Pa", 1e-6, 1.0, "tank pressure sensor gain"),
        _k("sensors.ptank_offset", "mV", -1e4, 1e4, "tank pressure sensor offset"),
        _k("sensors.ptank_noise", "mV", 0.0, 1e3, "tank pressure sensor noise, 1 sigma"),
        _k("sensors.xL_gain", "mV/m", 1.0, 1e7, "loading position sensor gain"),
        _k("sensors.xL_offset", "mV", -1e4, 1e4, "loading position sensor output at x_L = 0"),
        _k("sensors.xL_noise", "mV", 0.0, 1e3, "loading position sensor noise, 1 sigma"),
        _k("sensors.adc_bits", "", 1, 24, "ADC resolution in bits", int),
        _k("sensors.adc_min", "mV", -1e4, 1e4, "ADC input range low end"),
        _k("sensors.adc_max", "mV", -1e4, 2e4, "ADC input range high end"),
        # the rig's safety interlock (plant_emulator/interlock.py): what a rig's safety PLC trips on
        _k("interlock.relief_margin_Pa", "Pa", 0.0, 2e7, "trip when a chamber pressure exceeds the relief setting by "
           "more than this"),
        _k("interlock.p_floor_abs_Pa", "Pa", 0.0, 1e5, "trip when a chamber pressure falls below this (absolute)"),
        _k("interlock.endstop_margin_m", "m", 0.0, 0.05, "trip when the piston comes this close to an end stop"),
        _k("interlock.drive_saturation_s", "s", 0.01, 60.0, "trip when the drive command stays at its +-10 V limit "
           "longer than this"),
    ),
)


class _Group:
    """Read-only attribute view of one TOML table, e.g. ``params.motor.Kt``."""

    __slots__ = ("_prefix", "_values")

    def __init__(self, prefix: str, values: Mapping[str, Any]):
        object.__setattr__(self, "_prefix", prefix)
        object.__setattr__(self, "_values", values)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._values[f"{self._prefix}.{name}"]
        except KeyError:
            raise AttributeError(f"no plant parameter {self._prefix}.{name}") from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("plant parameters are read-only; use PlantParams.replace()")

    def __repr__(self) -> str:
        n = len(self._prefix) + 1
        inner = ", ".join(f"{k[n:]}={v!r}" for k, v in self._values.items() if k.startswith(self._prefix + "."))
        return f"{self._prefix}({inner})"


@dataclass(frozen=True)
class Band:
    """Where the real rig's value of one parameter may lie: ``[lo, hi]``, drawn log-uniformly if ``log``."""

    lo: float
    hi: float
    log: bool = False

    def contains(self, value: float) -> bool:
        return self.lo <= value <= self.hi

    def at(self, u: float) -> float:
        """The value at fraction ``u`` in [0, 1] of the band (geometric for a log band)."""
        if self.log:
            return self.lo * (self.hi / self.lo) ** u
        return self.lo + (self.hi - self.lo) * u

    def as_list(self) -> list[float]:
        return [self.lo, self.hi]


@dataclass(frozen=True)
class PlantParams:
    """Validated plant parameters (SI units).

    Access by table and key (``params.pump.D_p``), by dotted name
    (``params["pump.D_p"]``), or all at once (:meth:`as_dict`).  ``sources``
    maps each dotted name to the reason given in the file it came from;
    ``bands`` maps each uncertain parameter to its :class:`Band`.
    """

    values: Mapping[str, Any]
    sources: Mapping[str, str] = field(default_factory=dict)
    origin: str = str(DEFAULT_PARAMS_PATH)
    bands: Mapping[str, Band] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))
        object.__setattr__(self, "bands", MappingProxyType(dict(self.bands)))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        prefix = name + "."
        if any(k.startswith(prefix) for k in self.values):
            return _Group(name, self.values)
        raise AttributeError(f"no plant parameter table {name!r}")

    def __getitem__(self, dotted: str) -> Any:
        return self.values[dotted]

    def as_dict(self) -> dict[str, Any]:
        """Flat ``{dotted_name: value}`` copy."""
        return dict(self.values)

    def replace(self, overrides: Mapping[str, Any]) -> "PlantParams":
        """A new, re-validated parameter set with ``overrides`` applied."""
        values = self.as_dict()
        values.update(PLANT_SCHEMA.validate(overrides, "overrides", partial=True))
        _cross_check(values, "overrides")
        sources = dict(self.sources)
        sources.update({k: "override" for k in overrides})
        return PlantParams(values, sources, self.origin, self.bands)


def _sources_of(flat: Mapping[str, Any]) -> dict[str, str]:
    return {k: v.get("source", "") for k, v in flat.items() if isinstance(v, Mapping)}


def _split_bands(raw: Mapping[str, Any], where: str) -> tuple[dict[str, Any], dict[str, Band]]:
    """Take ``band`` / ``band_log`` out of the file's entries and validate them against value and range.

    Returns the entries without the band fields (for :meth:`Schema.validate`) and the bands.
    """
    entries: dict[str, Any] = {}
    bands: dict[str, Band] = {}
    for name, entry in raw.items():
        if not (isinstance(entry, Mapping) and any(f in entry for f in _BAND_FIELDS)):
            entries[name] = entry
            continue
        entries[name] = {k: v for k, v in entry.items() if k not in _BAND_FIELDS}
        if name not in PLANT_SCHEMA:
            continue  # the schema names the unknown key below
        key = PLANT_SCHEMA[name]
        band = entry.get("band")
        log = entry.get("band_log", False)

        def bad(msg: str) -> ConfigError:
            return ConfigError(f"{where}: key {name!r}: band = {band!r} is not allowed; {msg}")

        if not isinstance(log, bool):
            raise ConfigError(f"{where}: key {name!r}: band_log = {log!r} must be true or false")
        if not (isinstance(band, list) and len(band) == 2
                and all(isinstance(b, (int, float)) and not isinstance(b, bool) and math.isfinite(b) for b in band)):
            raise bad(f"expected [lo, hi], two finite numbers in {key.unit or 'dimensionless'}")
        lo, hi = float(band[0]), float(band[1])
        if not lo < hi:
            raise bad("lo must be below hi")
        if (key.min is not None and lo < key.min) or (key.max is not None and hi > key.max):
            raise bad(f"it must lie inside the key's allowed range, {key.allowed()}")
        if log and lo <= 0.0:
            raise bad("a log band needs lo > 0")
        value = entry.get("value")
        if isinstance(value, (int, float)) and not isinstance(value, bool) and not lo <= value <= hi:
            raise bad(f"it must contain the value {value!r}")
        bands[name] = Band(lo, hi, log)
    return entries, bands


def load_plant_params(
    path: str | os.PathLike | None = None,
    overrides: Mapping[str, Any] | None = None,
    rig: str | None = None,
) -> PlantParams:
    """Load plant parameters: shipped defaults, the ``rig``'s settings, then ``path``, then ``overrides``.

    ``rig`` names a rig of ``rigs.toml`` (:func:`rig_settings`; a condition's ``rig``);
    None or ``"default"`` is the shipped file alone.  ``path=None`` uses only the
    shipped ``default_params.toml``.  A user file may
    set any subset of keys.  Raises ConfigError (naming file, key, allowed range)
    on unknown keys, wrong units, out-of-range values or failed cross-checks.
    """
    raw_default, bands = _split_bands(read_toml_flat(DEFAULT_PARAMS_PATH), str(DEFAULT_PARAMS_PATH))
    values = PLANT_SCHEMA.validate(raw_default, str(DEFAULT_PARAMS_PATH))
    missing = [k for k, v in values.items() if v is None]
    if missing:
        raise ConfigError(f"{DEFAULT_PARAMS_PATH}: keys missing from the default file: {', '.join(missing)}")
    sources = _sources_of(raw_default)
    where = str(DEFAULT_PARAMS_PATH)
    if rig not in (None, "", DEFAULT_RIG):
        settings = rig_settings(rig)
        values.update(PLANT_SCHEMA.validate(settings, f"{RIGS_PATH} [{rig}]", partial=True))
        sources.update({k: f"rig {rig!r} ({RIGS_PATH.name})" for k in settings})
        where = f"{where} + rig {rig}"
    if path is not None:
        raw, user_bands = _split_bands(read_toml_flat(path), str(path))
        values.update(PLANT_SCHEMA.validate(raw, str(path), partial=True))
        bands.update(user_bands)
        sources.update({k: (v.get("source", "") if isinstance(v, Mapping) else f"set in {path}") for k, v in raw.items()})
        where = str(path)
    if overrides:
        values.update(PLANT_SCHEMA.validate(overrides, "overrides", partial=True))
        sources.update({k: "override" for k in overrides})
        where = f"{where} + overrides"
    _cross_check(values, where)
    return PlantParams(values, sources, where, bands)


def rig_names() -> tuple[str, ...]:
    """The rigs :func:`load_plant_params` knows: ``default`` and those of ``rigs.toml``."""
    return (DEFAULT_RIG, *read_toml_flat_tables(RIGS_PATH))


def read_toml_flat_tables(path: Path) -> dict[str, dict[str, Any]]:
    from hil_shared.config import read_toml

    doc = read_toml(path)
    out = {}
    for name, table in doc.items():
        if not isinstance(table, Mapping) or not isinstance(table.get("set"), Mapping):
            raise ConfigError(f"{path}: rig {name!r} needs a table 'set' of plant keys")
        out[name] = dict(table["set"])
    return out


def rig_settings(rig: str) -> dict[str, Any]:
    """The plant settings of a named rig in ``rigs.toml``; ConfigError naming the known rigs."""
    rigs = read_toml_flat_tables(RIGS_PATH)
    if rig not in rigs:
        raise ConfigError(f"no rig {rig!r}; known: {', '.join((DEFAULT_RIG, *rigs))} ({RIGS_PATH})")
    return rigs[rig]


def _cross_check(v: Mapping[str, Any], where: str) -> None:
    """Relations between keys that single-key ranges cannot express."""

    def fail(key: str, msg: str) -> None:
        raise ConfigError(f"{where}: key {key!r} = {v[key]!r} is not allowed; {msg}")

    if not v["cylinder.A2"] < v["cylinder.A1"]:
        fail("cylinder.A2", f"must be smaller than cylinder.A1 = {v['cylinder.A1']!r} m^2 (rod side is the annulus)")
    if not v["cylinder.p_relief"] > v["tank.p_set"]:
        fail("cylinder.p_relief", f"must be above tank.p_set = {v['tank.p_set']!r} Pa")
    if not v["valve.p_s"] > v["tank.p_set"]:
        fail("valve.p_s", f"must be above tank.p_set = {v['tank.p_set']!r} Pa")
    if not v["valve.p_0"] < v["tank.p_set"]:
        fail("valve.p_0", f"must be below tank.p_set = {v['tank.p_set']!r} Pa")
    if not v["loading.p_relief"] > v["tank.p_set"]:
        fail("loading.p_relief", f"must be above tank.p_set = {v['tank.p_set']!r} Pa")
    if not v["loading.p_s"] > v["valve.p_0"]:
        fail("loading.p_s", f"must be above valve.p_0 = {v['valve.p_0']!r} Pa")
    p_floor_gauge = v["fluid.p_cav_abs"] - v["fluid.p_atm"]
    if not v["valve.p_0"] > p_floor_gauge:
        fail("valve.p_0", f"must be above the cavitation floor {p_floor_gauge:g} Pa gauge")
    for static, coulomb in (("motor.T_s", "motor.T_c"), ("mass.F_s", "mass.F_f"), ("loading.F_s", "loading.F_f")):
        if not v[static] >= v[coulomb]:
            fail(static, f"must be at least {coulomb} = {v[coulomb]!r} (breakaway friction >= sliding friction)")
    if not v["sensors.adc_max"] > v["sensors.adc_min"]:
        fail("sensors.adc_max", f"must be above sensors.adc_min = {v['sensors.adc_min']!r} mV")
    # the tank's gas must be able to hold p_set (absolute pressure > 0)
    if not v["tank.p_set"] + v["fluid.p_atm"] > v["fluid.p_cav_abs"]:
        fail("tank.p_set", "must be above the cavitation floor")


def parameter_table_markdown(params: PlantParams | None = None) -> str:
    """The parameter table (key, value, unit, uncertainty band, range, source) as Markdown, for docs/model.md."""
    params = load_plant_params() if params is None else params
    lines = ["| key | value | unit | band | allowed | source / reason |", "|---|---|---|---|---|---|"]
    for key in PLANT_SCHEMA.keys:
        lo = "" if key.min is None else f"{key.min:g}"
        hi = "" if key.max is None else f"{key.max:g}"
        b = params.bands.get(key.name)
        band = "" if b is None else f"[{b.lo:g}, {b.hi:g}]" + (" log" if b.log else "")
        lines.append(
            f"| `{key.name}` | {params[key.name]:g} | {key.unit or '-'} | {band} | [{lo}, {hi}] "
            f"| {params.sources.get(key.name, '')} |"
        )
    return "\n".join(lines)
