"""``python -m mitsuba_backend --check``: print the chosen backend, or the fix, and exit 0/1."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from mitsuba_backend import BackendError, load_mitsuba, select_backend


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--check", action="store_true", help="also load mitsuba and run a kernel")
    args = parser.parse_args(argv)
    try:
        backend = select_backend()
        if args.check:
            mi = load_mitsuba()
            value = np.asarray(mi.Float(1.0) + 1.0).ravel()
            if value.tolist() != [2.0]:
                raise BackendError(f"probe kernel returned {value}, expected [2]")
    except BackendError as err:
        print(f"mitsuba_backend: {err}", file=sys.stderr)
        return 1
    print(f"mitsuba_backend: {backend.variant} ({backend.reason})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
