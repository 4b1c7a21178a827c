"""The C kit's build speaks like a compiler: warnings shown, --cflags, -I, --werror."""

from __future__ import annotations

import shutil

import pytest

from dut_adapters.c.__main__ import main as c_main

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on this host")

WARN_FW = """#include "hil_dut.h"
#include "my_gains.h"
int fw_init(const fw_config *cfg) { int unused; (void)cfg; return 0; }
int fw_step(const fw_inputs *in, fw_outputs *out)
{
    double u;
    (void)in;
    out->drive_V = u * MY_GAIN;
    out->valve1_V = 0.0;
    out->valve2_V = 0.0;
    return 0;
}
const char *fw_name(void) { return "warn"; }
"""


@pytest.fixture
def warn_fw(tmp_path):
    (tmp_path / "inc").mkdir()
    (tmp_path / "inc" / "my_gains.h").write_text("#define MY_GAIN 0.5\n")
    src = tmp_path / "warn_fw.c"
    src.write_text(WARN_FW)
    return src


def test_build_shows_the_compilers_warnings_and_finds_headers_with_I(warn_fw, tmp_path, capsys):
    argv = ["build", "--out", str(tmp_path / "out"), "--firmware", str(warn_fw), "-I", str(tmp_path / "inc"),
            "--no-shared", "--cflags=-DUNUSED_FLAG=1"]
    assert c_main(argv) == 0
    err = capsys.readouterr().err
    assert "unused variable" in err and "-Wunused-variable" in err
    assert "uninitialized" in err and "warn_fw.c:8" in err
    assert c_main(argv) == 0  # a cached build says the same
    assert "unused variable" in capsys.readouterr().err


def test_werror_fails_the_build_on_those_warnings_and_a_missing_include_dir_is_refused(warn_fw, tmp_path, capsys):
    out = str(tmp_path / "out")
    assert c_main(["build", "--out", out, "--firmware", str(warn_fw), "-I", str(tmp_path / "inc"), "--no-shared",
                   "--werror"]) == 2
    err = capsys.readouterr().err
    assert "all warnings being treated as errors" in err and "failed (exit 1)" in err
    assert c_main(["build", "--out", out, "--firmware", str(warn_fw), "--no-shared"]) == 2  # my_gains.h not found
    assert "my_gains.h" in capsys.readouterr().err
    assert c_main(["build", "--out", out, "--firmware", str(warn_fw), "-I", str(tmp_path / "nope")]) == 2
    assert "include directory" in capsys.readouterr().err
