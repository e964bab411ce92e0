"""Run every benchmark: ``python bench/run.py`` (or one: ``python bench/run.py fit``).

Each ``bench/bench_<stage>.py`` has a ``main()`` that prints its figures and the ratio
against a named baseline measured in the same run.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def main(argv: list[str]) -> None:
    here = Path(__file__).parent
    wanted = set(argv)
    for path in sorted(here.glob("bench_*.py")):
        stage = path.stem.removeprefix("bench_")
        if wanted and stage not in wanted:
            continue
        print(f"=== {stage} ({path.name}) ===", flush=True)
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        module.main()
        print()


if __name__ == "__main__":
    main(sys.argv[1:])
