"""``python -m dut_adapters.c build --out DIR``: build the C DUT kit and a firmware (cached by content hash).

``python -m dut_adapters.c doc [--write]``: check (or rewrite) the generated sections of the DUT docs.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from hil_shared.errors import HilError


def _key_value(text: str) -> tuple[str, float]:
    key, sep, value = text.partition("=")
    try:
        if not sep or not key:
            raise ValueError
        return key.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KEY=NUMBER") from None


def main(argv: list[str] | None = None) -> int:
    from .build import EXAMPLE_PID, build

    parser = argparse.ArgumentParser(prog="python -m dut_adapters.c",
                                     description="Build the pcds-hil C DUT kit and a firmware on it.")
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build libhil_dut.a, the firmware executable and its shared library")
    b.add_argument("--out", required=True, metavar="DIR", help="output directory (cache per content hash inside)")
    b.add_argument("--firmware", action="append", metavar="SRC",
                   help=f"firmware C source (repeatable; default: the example {EXAMPLE_PID.name})")
    b.add_argument("--name", metavar="NAME", help="executable name (default: the first source's stem)")
    b.add_argument("--no-shared", action="store_true", help="do not build lib<NAME>.so")
    b.add_argument("--nominal", metavar="FILE", help="nominal parameter TOML for reference_params.h "
                   "(default: the reference DUT's)")
    b.add_argument("--nominal-set", type=_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="override one nominal parameter in reference_params.h (repeatable)")
    b.add_argument("--dbc", metavar="FILE", help="the protocol DBC (default: the packaged one)")
    b.add_argument("--cc", metavar="CC", help="C compiler (default: $CC, cc, gcc)")
    b.add_argument("--cflags", default="", metavar="FLAGS",
                   help="more compiler flags, after the kit's (-std=c11 -O2 -Wall -Wextra ...), e.g. --cflags='-DGAIN=2 -g'")
    b.add_argument("-I", dest="include", action="append", default=[], metavar="DIR",
                   help="a directory of your firmware's headers (repeatable)")
    b.add_argument("--werror", action="store_true", help="treat the firmware's warnings as errors (-Werror)")
    b.add_argument("--json", action="store_true", help="print the products as one JSON object")
    d = sub.add_parser("doc", help="regenerate (or check) the generated sections of docs/dut.md and docs/c_dut_kit.md")
    d.add_argument("--write", action="store_true", help="rewrite the documents in place (default: check them)")
    args = parser.parse_args(argv)
    if args.command == "doc":
        from .contract_doc import main as doc_main

        return doc_main(["--write"] if args.write else [])
    try:
        result = build(args.out, firmware=args.firmware or (EXAMPLE_PID,), name=args.name, shared=not args.no_shared,
                       nominal=args.nominal, nominal_set=dict(args.nominal_set) or None, dbc=args.dbc, cc=args.cc,
                       extra_cflags=shlex.split(args.cflags), include_dirs=args.include, werror=args.werror)
    except HilError as err:
        print(f"python -m dut_adapters.c build: {err}", file=sys.stderr)
        return 2
    for said in result.warnings:  # as the compiler printed them, so a build speaks like one
        print(said, file=sys.stderr)
    products = {"executable": str(result.executable), "static_library": str(result.static_library),
                "shared_library": str(result.shared_library) if result.shared_library else None,
                "include_dir": str(result.include_dir), "digest": result.digest, "cached": result.cached,
                "compiler": result.compiler}
    if args.json:
        print(json.dumps(products))
    else:
        for key, value in products.items():
            if value is not None:
                print(f"{key:15s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
