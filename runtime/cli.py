"""The `crane` command line."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="crane", description="Loader crane controller runtime")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("demo", help="run the end-to-end demo and print its summary")
    args = parser.parse_args(argv)
    if args.command == "demo":
        from runtime.demo import main as demo

        return demo()
    return 2


if __name__ == "__main__":
    sys.exit(main())
