"""``hil run --view``: the run streamed to rerun as it goes, with the recorded .rrd's blueprint."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path


import hil
from hil.live_view import LiveView
from hil_shared.conditions import get_condition

sys.path.insert(0, str(Path(__file__).parent))
from test_rerun_view import _rows_per_entity  # noqa: E402

COND = get_condition("table1-1").with_overrides(id="live", duration_s=1.2, settle_s=0.5, ramp_s=0.2)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_view_streams_every_entity_of_the_recorded_rrd_to_a_rerun_server(tmp_path):
    import rerun as rr

    from hil_reports.rerun_view import make_rrd

    owner = rr.RecordingStream("hil_test_server")  # an in-process rerun gRPC server on this host
    url = rr.serve_grpc(grpc_port=_free_port(), recording=owner)
    url = url.replace("0.0.0.0", "127.0.0.1")
    views = []

    def watch(run_dir):
        # the live view streams to the server; a copy of the same stream goes to a file the test can read
        views.append(LiveView(run_dir, url, save=tmp_path / "streamed.rrd"))
        return views[0]

    res = hil.run(COND, dut="pid", out=str(tmp_path), watch=watch)
    assert res.outcome == "pass", res.reason
    (view,) = views
    assert view.error is None and view.where == url
    assert view.rows == 1200  # every step reached the viewer
    streamed = _rows_per_entity(tmp_path / "streamed.rrd")
    recorded = _rows_per_entity(make_rrd(res.run_dir, envelope_steps=None))  # the live view sends every sample
    assert len(streamed) > 20, streamed
    assert streamed == recorded  # the live view showed every entity of the recorded .rrd, row for row
    for entity in ("/force/ref", "/force/actual", "/force/error", "/pressure/p1", "/command/drive_V"):
        assert streamed[entity] == 1200, entity


def test_hil_run_view_without_a_display_spawns_nothing_and_says_so(tmp_path):
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    hil_exe = Path(sys.executable).with_name("hil")
    proc = subprocess.run([str(hil_exe), "run", "--condition", "table1-1", "--duration", "1.2", "--view", "-q",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "no display here" in proc.stderr and "no viewer spawned" in proc.stderr
    assert "streaming" not in proc.stderr


def test_connect_without_view_is_refused(tmp_path, capsys):
    from hil.cli import main

    assert main(["run", "--connect", "rerun+http://127.0.0.1:1/proxy", "--out", str(tmp_path)]) == 2
    assert "give --view with it" in capsys.readouterr().err
