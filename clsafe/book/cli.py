"""The book: ``book.toml`` profiles, the headless nbclient runner, and the artifact store.

Command line::

    python -m clsafe.book run [--profile P] [--chapters 01,02] [--build-dir DIR]
                              [--executor local|ray] [--address auto|HOST:PORT] [--workers N] [--grid-only]
                              [--load-only]
    python -m clsafe.book plan [--profile P] [--workers N]
    python -m clsafe.book validate
    python -m clsafe.book list
    python -m clsafe.book doctor [--json] [--no-check]

With ``--executor`` the run first builds every artifact the chapters need as the grid of
:mod:`clsafe.grid` -- ``local``: the embedded process pool of ``--workers`` processes; ``ray``: Ray
core tasks on an embedded Ray (no ``--address``) or on a cluster (``--address auto`` or
``HOST:PORT``) -- and then executes the chapters, which find everything in the store. Without
``--executor`` the chapters build what they miss themselves, one stage after another; with ``--load-only`` they
build nothing, and a chapter that asks for an artifact the store lacks fails naming it. ``plan`` prints the grid:
tasks and core-hours per stage (the cost model of ``clsafe/grid_costs.json``) and the wall time
for N workers.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from clsafe.book.profiles import load_book
from clsafe.book.runner import ChapterFailed, build_grid, run_book
from clsafe.config import DEFAULT_PROFILE, PROFILE_ENV, BookError

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m clsafe.book", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    p_run = sub.add_parser("run", help="execute the chapters headless and write build/<profile>/")
    p_run.add_argument("--profile", default=None, help=f"profile name (default ${PROFILE_ENV} or {DEFAULT_PROFILE})")
    p_run.add_argument("--chapters", default="", help="comma-separated chapter keys, e.g. 01,02 (default: all)")
    p_run.add_argument("--build-dir", default=None, help="output folder (default build/<profile>)")
    p_run.add_argument("--executor", choices=("local", "ray"), default=None,
                       help="build the whole grid through this executor first (local: embedded process pool; "
                            "ray: Ray core tasks); without it the chapters build what they miss")
    p_run.add_argument("--address", default=None,
                       help="with --executor ray: auto or HOST:PORT of a running Ray cluster (default: start an embedded Ray)")
    p_run.add_argument("--workers", type=int, default=None,
                       help="local: processes (default the profile's agent_workers); ray: most tasks in flight")
    p_run.add_argument("--grid-only", action="store_true", help="build the grid's artifacts, execute no chapter")
    p_run.add_argument("--load-only", action="store_true",
                       help="the chapters only load artifacts (after the grid, or from an earlier run); one that "
                            "asks for a missing artifact fails, naming it")
    p_plan = sub.add_parser("plan", help="print the grid: tasks and core-hours per stage, wall time for N workers")
    p_plan.add_argument("--profile", default=None, help=f"profile name (default ${PROFILE_ENV} or {DEFAULT_PROFILE})")
    p_plan.add_argument("--workers", type=int, action="append", default=None,
                        help="worker counts to report (repeatable; default 2, 16 and 64)")
    sub.add_parser("validate", help="check book.toml and exit")
    sub.add_parser("list", help="list chapters and profiles")
    p_doc = sub.add_parser("doctor", help="print what decides reproducibility here and check the golden digests")
    p_doc.add_argument("--json", action="store_true", help="the report as JSON")
    p_doc.add_argument("--no-check", action="store_true", help="skip the golden digests (a few seconds of training)")
    args = parser.parse_args(argv)
    if args.cmd == "doctor":
        from clsafe import doctor

        return doctor.main(as_json=args.json, check=not args.no_check)
    try:
        book = load_book()
        if args.cmd == "validate":
            print(f"book.toml ok: {len(book.chapters)} chapters, profiles {sorted(book.profiles)}")
        elif args.cmd == "list":
            for ch in book.chapters:
                print(f"{ch.key}  {ch.file}  (timeout {ch.timeout:.0f} s)")
            print("profiles:", ", ".join(sorted(book.profiles)))
        elif args.cmd == "plan":
            from clsafe import grid

            print(grid.format_plan(grid.plan(book.profile(args.profile), workers=args.workers or (2, 16, 64))))
        else:
            if args.executor is None and (args.address or args.workers or args.grid_only):
                raise BookError("--address, --workers and --grid-only need --executor local or --executor ray")
            if args.grid_only and args.load_only:
                raise BookError("--load-only is how the chapters run; --grid-only runs none: pass one of them")
            if args.executor is not None:
                build_grid(book.profile(args.profile), args.executor, address=args.address, workers=args.workers,
                           build=args.build_dir)
            if not args.grid_only:
                run_book(args.profile, args.chapters.split(",") if args.chapters else None, args.build_dir, book=book,
                         load_only=args.load_only)
    except (BookError, ChapterFailed) as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 1
    return 0

