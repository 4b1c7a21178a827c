"""pytest helpers beyond the plugin's fixtures: a campaign file as test parameters (``docs/pytest.md``).

::

    import pytest
    from hil.testing import campaign_cells

    @pytest.mark.parametrize("cell", campaign_cells("nightly.toml"))
    def test_nightly(cell, hil_run_cell):
        hil_run_cell(cell)          # fails the test unless the cell passes its limits

One test item per cell, with the cell's key as its id (``test_nightly[acme/table1-1/s0/band-0/none]``),
so ``-k table1-1`` and ``--lf`` select cells; the measurements of each cell's run become JUnit
properties (``--junitxml``), and ``--hil-baseline DIR`` judges each cell against the same cell of a
baseline with the file's ``[baseline]`` limits.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def campaign_cells(path: str | os.PathLike, *, dut_args: tuple[str, ...] = ()) -> list[Any]:
    """The cells of a campaign file as ``pytest.param`` values, ids = cell keys, marked ``hil_campaign``.

    Relative paths are taken from the calling test file's folder when not found from the working
    directory.  A campaign file that cannot be read is a collection error naming the key.
    """
    import inspect

    import pytest

    from hil.campaign.file import load_campaign_file
    from hil.campaign.matrix import expand

    p = Path(path)
    if not p.is_absolute() and not p.is_file():
        caller = Path(inspect.stack()[1].filename).resolve().parent
        p = caller / p
    cf = load_campaign_file(p)
    cells = expand(cf, Path("hil-runs"), dut_args=dut_args)  # the fixture puts each run under hil_out
    return [pytest.param(c, id=c.key, marks=pytest.mark.hil_campaign) for c in cells]
