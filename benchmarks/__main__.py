"""``make bench``: run every benchmark, printing their tables in one run."""

from __future__ import annotations

import importlib
import platform
import sys

BENCHMARKS = ("benchmarks.bench_controller", "benchmarks.bench_giwc")


def main(argv: list[str]) -> int:
    names = [f"benchmarks.{a}" for a in argv] or list(BENCHMARKS)
    print(
        f"# Benchmarks on {platform.node()}: "
        f"{platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}\n"
    )
    for name in names:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError:
            print(f"(skipped {name}: not present)\n")
            continue
        print(f"## {name.split('.')[-1]}\n")
        saved, sys.argv = sys.argv, [name]  # each benchmark parses its own options
        try:
            module.main()
        finally:
            sys.argv = saved
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
