"""Every firmware gets the realtime treatment the reference gets (issue 19, item 6): a DUT that knows only
python-can and cantools (``dut_adapters/examples/python_can_dut.py``), started as ``--dut-cmd``, runs table1-1 in realtime
ten times in a row, placed by the harness (SCHED_FIFO 5 on the CPU the emulator's loop does not use).

What is asserted, on purpose for a shared, loaded machine: no run is the firmware's ``fail`` (before, the
same firmware failed 2 runs of 2 on a quiet machine with "no DutCommand answering steps ..."), every
``error`` is ``host_overloaded`` with the host's figures (the machine took the CPU: nothing about the firmware
was judged), and the harness did place the DUT.  The passes are counted and printed with the load, not
asserted: on a quiet machine all ten pass; under other engineers' load some runs are the host's.
"""

from __future__ import annotations

import json
import os
import sys
from collections import Counter
from pathlib import Path

import pytest

from hil.cli import main

HERE = Path(__file__).parent
RUNS = 10


@pytest.mark.hil_realtime
@pytest.mark.timeout(1800)
def test_a_python_can_only_firmware_is_never_failed_in_ten_realtime_runs_of_table1_1(tmp_path, capsys):
    outcomes, lines = Counter(), []
    for i in range(RUNS):
        load = os.getloadavg()[0]
        out = tmp_path / f"run{i}"
        code = main(["run", "--condition", "table1-1", "--mode", "realtime", "--duration", "10", "--out", str(out),
                     "-q", "--startup-timeout-s", "120", "--dut-cmd", sys.executable, "-m",
                     "dut_adapters.examples.python_can_dut"])
        (run_dir,) = out.iterdir()
        r = json.loads((run_dir / "result.json").read_text())
        outcomes[r["outcome"]] += 1
        host = r["timing"].get("host") or {}
        lines.append(f"run {i + 1}: {r['outcome']} (exit {code}) at load {load:.1f}: answered "
                     f"{r['steps']['answered']}/{r['steps']['done']}, misses {host.get('misses')} (host's "
                     f"{host.get('host_misses')}), overruns {r['timing'].get('overruns')}; {r['reason'] or ''}")
        assert r["outcome"] != "fail", "\n".join(lines)
        if r["outcome"] == "error":
            assert r["reason_code"] == "host_overloaded", "\n".join(lines)
        placed = r["timing"]["dut_placement"]["applied"]
        assert placed.get("sched_fifo") == 5 and placed.get("cpu_affinity"), r["timing"]["dut_placement"]
    with capsys.disabled():
        print(f"\npython-can firmware, table1-1 realtime 10 s x {RUNS}: {outcomes['pass']} pass, "
              f"{outcomes['error']} error (host_overloaded), {outcomes['fail']} fail\n" + "\n".join(lines))
    assert outcomes["pass"] + outcomes["error"] == RUNS
