"""``python -m hil`` (the same as the ``hil`` console script)."""

import sys


def _main() -> int:
    from hil.cli import main

    return main(None)


if __name__ == "__main__":
    sys.exit(_main())
