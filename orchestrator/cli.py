"""The ``amb`` command."""
from __future__ import annotations

import argparse
import sys


def _cmd_build(args) -> int:
    from fmus.build import BuildError, build_all

    try:
        paths = build_all(args.out, parameter_set=args.parameter_set)
    except BuildError as e:
        print(f"amb build: error: {e}", file=sys.stderr)
        return 2
    for name, p in paths.items():
        print(f"{name:10s} {p}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="amb",
        description="Co-simulation of the MECOS miniVS five-axis active magnetic bearing rig "
                    "(rotor, amplifier/sensor and controller FMUs).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    b = sub.add_parser("build", help="build the three FMUs (Rotor, Amplifier, Controller) from source",
                       description="Build Rotor.fmu, Amplifier.fmu and Controller.fmu (FMI 2.0 co-simulation, "
                                   "pythonfmu) from the installed sources into a folder.")
    b.add_argument("--out", default="build/fmus", metavar="DIR", help="output folder (default: %(default)s)")
    b.add_argument("--parameter-set", default="A", choices=["A", "B"],
                   help="rig parameter set baked in as the FMUs' default values (default: %(default)s)")
    b.set_defaults(func=_cmd_build)
    return parser


def main(argv=None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
