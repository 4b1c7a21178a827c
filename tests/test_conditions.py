"""Conditions as data: the paper's six, user files, validation."""

from __future__ import annotations

import numpy as np
import pytest

from hil_shared.conditions import PAPER_CONDITION_IDS, builtin_conditions, get_condition, load_conditions
from hil_shared.errors import ConfigError


def test_paper_conditions_match_experiments_table():
    conds = builtin_conditions()
    assert set(PAPER_CONDITION_IDS) <= set(conds)
    expected = {  # id: (force amplitude N, force Hz, disturbance amplitude m, disturbance Hz)
        "table1-1": (1000, 0.5, 0, None), "table1-2": (2000, 0.5, 0, None),
        "table2-1": (0, None, 0.008, 1.0), "table2-2": (0, None, 0.012, 2.0),
        "table3-1": (1000, 0.5, 0.008, 1.0), "table3-2": (1000, 0.5, 0.012, 1.0),
        "table3-1-2hz": (1000, 0.5, 0.008, 2.0),  # Fig. 22's caption variant (experiments.md)
    }
    for cid, (fa, ff, xa, xf) in expected.items():
        c = conds[cid]
        assert c.force.peak() == fa
        assert c.disturbance.peak() == xa
        if ff:
            assert c.force.params["frequency_Hz"] == ff
        if xf:
            assert c.disturbance.params["frequency_Hz"] == xf


def test_sine_profile_fades_in_then_reaches_amplitude():
    c = get_condition("table2-2")
    t = c.times(1e-3)
    x = c.x_L_ref_m(t)
    assert len(t) == round(c.duration_s / 1e-3)
    assert x[0] == 0.0
    assert np.max(np.abs(x[t < c.ramp_s])) < 0.012
    assert np.max(np.abs(x[t > 1.0])) == pytest.approx(0.012, rel=1e-3)


def test_user_condition_file_with_points_profile(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text(
        '[ramp-up]\nduration_s = 2.0\nsettle_s = 0.5\nseed = 4\n'
        'force = { kind = "points", t_s = [0.0, 1.0, 2.0], values = [0.0, 500.0, 500.0] }\n'
    )
    c = get_condition("ramp-up", [f])
    assert c.seed == 4
    assert c.force.sample(np.array([0.5, 1.5])) == pytest.approx([250.0, 500.0])


@pytest.mark.parametrize(
    "body, message",
    [
        ('[x]\nforce = { kind = "square" }\n', "kind = 'square'"),
        ('[x]\nforce = { kind = "sine", amplitude = 1.0 }\n', "needs frequency_Hz"),
        ('[x]\nforce = { kind = "sine", amplitude = 1.0, frequency_Hz = -2.0 }\n', r"frequency_Hz = -2.0: outside the allowed range; expected a finite number in \[0 \(exclusive\), 1000\] Hz"),
        ('[x]\nduration = 3.0\n', "unknown key"),
        ('[x]\nduration_s = 1.0\nsettle_s = 2.0\n', "must be shorter"),
        ('[x]\nforce = { kind = "sine", amplitude = "big", frequency_Hz = 1.0 }\n', "expected a finite number"),
    ],
)
def test_bad_condition_files_name_file_condition_and_key(tmp_path, body, message):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises(ConfigError, match=message) as info:
        load_conditions(f)
    assert "bad.toml" in str(info.value)


def test_unknown_condition_lists_known_ones():
    with pytest.raises(ConfigError, match="known conditions: .*table1-1, table1-2"):
        get_condition("table9-9")
