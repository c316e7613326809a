"""Run the benchmark modules and update their sections of BENCHMARKS.md in place.

Every ``bench/<name>.py`` that defines ``main()`` is run (or only those named on the command
line); ``main()`` returns Markdown. Each module's section sits between marker comments under a
heading of its own, so rerunning one module replaces its section and leaves the others alone.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "BENCHMARKS.md"
HEADER = ("# Benchmarks\n\nFigures measured by `make bench` (`python -m bench`); each section says the command "
          "that produced it and the machine it ran on.\n")


def modules() -> list[str]:
    here = Path(__file__).resolve().parent
    return sorted(m.name for m in pkgutil.iter_modules([str(here)]) if not m.name.startswith("_"))


def update_section(text: str, name: str, body: str) -> str:
    """Replace (or append) the section of module ``name`` in the Markdown ``text``."""
    begin, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    block = f"{begin}\n{body.strip()}\n{end}"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if pattern.search(text):
        return pattern.sub(lambda _: block, text, count=1)
    if not text.strip():
        text = HEADER
    return text.rstrip() + "\n\n" + block + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"modules to run (default: all of {', '.join(modules())})")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="the Markdown file to update (default BENCHMARKS.md)")
    args = ap.parse_args(argv)
    names = args.names or modules()
    unknown = [n for n in names if n not in modules()]
    if unknown:
        print(f"python -m bench: no benchmark module {', '.join(unknown)} (known: {', '.join(modules())})",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    for name in names:
        mod = importlib.import_module(f"bench.{name}")
        if not callable(getattr(mod, "main", None)):
            continue
        t0 = time.perf_counter()
        print(f"bench: running {name} ...", file=sys.stderr, flush=True)
        body = mod.main()
        if not isinstance(body, str):   # a benchmark that cannot run here (e.g. no GPU) says so itself
            print(f"bench: {name} gave no section (nothing measured on this machine)", file=sys.stderr)
            continue
        print(f"bench: {name} done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        text = out.read_text() if out.exists() else ""
        tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
        tmp.write_text(update_section(text, name, body))
        os.replace(tmp, out)
    print(f"bench: updated {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
