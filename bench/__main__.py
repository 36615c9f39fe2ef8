"""Run every benchmark of bench/ in turn: `make bench`, or `python -m bench NAME ...`.

Each module bench/NAME.py exposes ``main() -> None`` that prints its own figures,
with the baseline it compares against measured in the same run.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    names = argv or sorted(m.name for m in pkgutil.iter_modules([str(here)]) if not m.name.startswith("_"))
    for name in names:
        module = importlib.import_module(f"bench.{name}")
        print(f"== bench/{name}.py", flush=True)
        t0 = time.perf_counter()
        module.main()
        print(f"== bench/{name}.py done in {time.perf_counter() - t0:.1f} s\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
