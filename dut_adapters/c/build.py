"""Build the C DUT kit and a firmware with the system C compiler, cached by content hash.

:func:`build` generates the codec (``cantools generate_c_source`` on the DBC) and the
parameter headers (:mod:`.generate`), compiles the kit into ``libhil_dut.a``, links
the firmware against it into an executable and, if asked, builds the firmware alone
as a shared library for the Python host (:mod:`dut_adapters.launch.sharedlib`).

Everything a build depends on -- the kit and firmware sources, the generated headers,
the DBC, the cantools version, the compiler's identity and the flags -- goes into one
SHA-256; the products live in ``OUT/<hash>/`` and a second build with the same inputs
only copies them into place.  The stable names in ``OUT/`` (``pid_firmware``,
``libhil_dut.a``, ``libpid_firmware.so``, ``include/``) are replaced atomically.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from hil_shared.errors import ConfigError, HilError

from . import generate

HERE = Path(__file__).resolve().parent
KIT_DIR = HERE / "kit"
EXAMPLES_DIR = HERE / "examples"
KIT_HEADER = KIT_DIR / "hil_dut.h"
KIT_SOURCES = (KIT_DIR / "hil_dut.c", KIT_DIR / "hil_bus.c")
EXAMPLE_PID = EXAMPLES_DIR / "pid_firmware.c"
#: bump when the build recipe changes in a way the hashed inputs do not show
RECIPE_VERSION = "1"
#: C11, warnings on, no FMA contraction (the C PID must compute what the Python PID computes)
CFLAGS = ("-std=c11", "-O2", "-Wall", "-Wextra", "-ffp-contract=off", "-fPIC")


class CompilerNotFound(HilError):
    """No C compiler on this machine (``$CC``, ``cc`` or ``gcc``)."""


class BuildError(HilError):
    """The C compiler refused the kit or a firmware (the message carries its output)."""


@dataclass(frozen=True)
class BuildResult:
    """What a build made: the firmware executable, the kit library, optionally the firmware as a .so."""

    executable: Path
    static_library: Path
    include_dir: Path
    shared_library: Path | None
    digest: str
    cached: bool
    compiler: str
    commands: tuple[str, ...] = field(default=(), compare=False)
    #: the compiler's diagnostics (warnings) as it printed them, one entry per command that printed any
    warnings: tuple[str, ...] = field(default=(), compare=False)


def find_compiler(cc: str | None = None) -> str:
    """The C compiler to use: ``cc`` if given, else ``$CC``, else ``cc``, else ``gcc`` (found on PATH)."""
    candidates = [cc] if cc else [os.environ.get("CC") or "", "cc", "gcc"]
    for name in candidates:
        if name and shutil.which(shlex.split(name)[0]):
            return name
    raise CompilerNotFound("no C compiler found (tried " + ", ".join(c for c in candidates if c) +
                           "); install gcc or clang, or set CC")


def find_archiver() -> str:
    """``$AR`` or ``ar`` (binutils), for the kit's static library."""
    name = os.environ.get("AR") or "ar"
    if not shutil.which(shlex.split(name)[0]):
        raise CompilerNotFound(f"no archiver {name!r} found (binutils); install it or set AR")
    return name


def compiler_identity(cc: str) -> str:
    """``cc --version``'s first line (part of the cache key)."""
    try:
        proc = subprocess.run([*shlex.split(cc), "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise CompilerNotFound(f"C compiler {cc!r} cannot be run: {err}") from err
    return (proc.stdout or proc.stderr).splitlines()[0] if (proc.stdout or proc.stderr) else cc


def _sha(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()


def _run(cmd: list[str], cwd: Path, log: list[str], warnings: list[str] | None = None) -> None:
    log.append(shlex.join(cmd))
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{shlex.join(cmd)} failed (exit {proc.returncode}):\n{(proc.stderr + proc.stdout).strip()}")
    said = (proc.stderr + proc.stdout).strip()
    if said and warnings is not None:
        warnings.append(said)


def _install(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` atomically (a parallel build never sees half a file)."""
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    shutil.copy2(src, tmp)
    os.replace(tmp, dst)


def build(out_dir: str | Path, *, firmware: Sequence[str | Path] = (EXAMPLE_PID,), name: str | None = None,
          shared: bool = True, nominal: str | Path | None = None, nominal_set: Mapping[str, Any] | None = None,
          dbc: str | Path | None = None, cc: str | None = None, extra_cflags: Sequence[str] = (),
          include_dirs: Sequence[str | Path] = (), werror: bool = False) -> BuildResult:
    """Build the kit and ``firmware`` (C sources) into ``out_dir``; see the module docstring.

    ``name`` defaults to the first source's stem (``pid_firmware``); ``shared`` also builds
    ``lib<name>.so`` from the firmware sources alone.  ``nominal``/``nominal_set`` choose the
    parameters written into ``reference_params.h``; ``dbc`` the protocol (default: the packaged one).
    ``extra_cflags`` go after the kit's (``-Wall -Wextra`` included), ``include_dirs`` become ``-I``
    (their headers are part of the cache key), ``werror`` turns the firmware's warnings into errors.
    The compiler's warnings are in ``BuildResult.warnings`` (a cached build repeats them).
    """
    from hil_shared.protocol.codec import DEFAULT_DBC

    sources = [Path(s).resolve() for s in firmware]
    if not sources:
        raise ConfigError("C build: no firmware source given")
    for src in sources:
        if not src.is_file():
            raise ConfigError(f"C build: firmware source {src} does not exist")
    name = name or sources[0].stem
    if not name.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"C build: name {name!r} must be letters, digits, '_' or '-'")
    dbc_path = Path(dbc).resolve() if dbc is not None else Path(DEFAULT_DBC)
    if not dbc_path.is_file():
        raise ConfigError(f"C build: DBC file {dbc_path} does not exist")
    compiler = find_compiler(cc)
    find_archiver()
    cflags = list(CFLAGS) + list(extra_cflags)
    user_inc = []
    for d in include_dirs:
        d = Path(d).resolve()
        if not d.is_dir():
            raise ConfigError(f"C build: include directory {d} does not exist")
        user_inc.append(d)
    fw_flags = [f for d in user_inc for f in ("-I", str(d))] + (["-Werror"] if werror else [])

    import cantools

    headers = {
        "hil_protocol.h": generate.protocol_header(dbc_path),
        "hil_options.h": generate.options_header(),
        "reference_params.h": generate.reference_header(nominal, nominal_set),
    }
    inputs = [RECIPE_VERSION.encode(), compiler.encode(), compiler_identity(compiler).encode(),
              " ".join(cflags).encode(), f"cantools {cantools.__version__}".encode(), name.encode(),
              str(shared).encode(), dbc_path.read_bytes(), KIT_HEADER.read_bytes()]
    inputs += [p.read_bytes() for p in KIT_SOURCES]
    inputs += [p.name.encode() + b"\0" + p.read_bytes() for p in sources]
    inputs += [k.encode() + b"\0" + v.encode() for k, v in sorted(headers.items())]
    inputs += [" ".join(fw_flags).encode()]
    inputs += [str(h).encode() + b"\0" + h.read_bytes() for d in user_inc for h in sorted(d.rglob("*.h"))]
    digest = _sha(*inputs)

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    final = out / digest[:16]
    manifest = final / "manifest.json"
    cached = manifest.is_file()
    log: list[str] = []
    warnings: list[str] = []
    if not cached:
        work = Path(tempfile.mkdtemp(prefix=f".build-{digest[:8]}-", dir=out))
        os.chmod(work, 0o755)
        try:
            _compile(work, compiler, cflags, dbc_path, headers, sources, name, shared, log, fw_flags, warnings)
            (work / "manifest.json").write_text(json.dumps(
                {"digest": digest, "name": name, "compiler": compiler, "cflags": cflags, "commands": log,
                 "firmware_flags": fw_flags, "warnings": warnings,
                 "firmware": [str(s) for s in sources], "dbc": str(dbc_path)}, indent=2) + "\n")
            try:
                os.rename(work, final)
            except OSError:  # a parallel build got there first: same inputs, same products
                if not manifest.is_file():
                    raise
        finally:
            shutil.rmtree(work, ignore_errors=True)
    else:
        done = json.loads(manifest.read_text())
        log, warnings = list(done.get("commands", [])), list(done.get("warnings", []))
    exe, lib = out / name, out / "libhil_dut.a"
    _install(final / name, exe)
    _install(final / "libhil_dut.a", lib)
    so = None
    if shared:
        so = out / f"lib{name}.so"
        _install(final / f"lib{name}.so", so)
    include = out / "include"
    include.mkdir(exist_ok=True)
    for header in sorted((final / "include").iterdir()):
        _install(header, include / header.name)
    return BuildResult(executable=exe, static_library=lib, include_dir=include, shared_library=so, digest=digest,
                       cached=cached, compiler=compiler, commands=tuple(log), warnings=tuple(warnings))


def _compile(work: Path, cc: str, cflags: list[str], dbc: Path, headers: Mapping[str, str],
             sources: list[Path], name: str, shared: bool, log: list[str], fw_flags: Sequence[str] = (),
             warnings: list[str] | None = None) -> None:
    include = work / "include"
    include.mkdir()
    generate.generate_codec(dbc, include)
    for fname, text in headers.items():
        (include / fname).write_text(text)
    shutil.copy2(KIT_HEADER, include / KIT_HEADER.name)
    ccv = shlex.split(cc)
    inc = ["-I", str(include)]
    objects = []
    for src in [*KIT_SOURCES, include / "pcds.c"]:
        obj = work / (src.stem + ".o")
        _run([*ccv, *cflags, *inc, "-c", str(src), "-o", str(obj)], work, log, warnings)
        objects.append(obj)
    (include / "pcds.c").rename(work / "pcds.c")  # the include dir ships headers only
    _run([*shlex.split(find_archiver()), "rcs", str(work / "libhil_dut.a"), *map(str, objects)], work, log)
    fw_objects = []
    for i, src in enumerate(sources):
        obj = work / f"fw{i}_{src.stem}.o"
        _run([*ccv, *cflags, *inc, *fw_flags, "-c", str(src), "-o", str(obj)], work, log, warnings)
        fw_objects.append(str(obj))
    _run([*ccv, "-o", str(work / name), *fw_objects, str(work / "libhil_dut.a"), "-lm"], work, log)
    if shared:
        _run([*ccv, "-shared", "-o", str(work / f"lib{name}.so"), *fw_objects, "-lm"], work, log)
