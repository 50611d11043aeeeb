"""``python -m wh_rl.replay``: list, check and show traces (``wh_rl.traces.reader``).

    python -m wh_rl.replay eval.mcap             # the replications: tasks, selection, outcome, regret
    python -m wh_rl.replay eval.mcap --show 3    # replication 3 as an animation in the terminal
    python -m wh_rl.replay eval.mcap --check     # replay every recorded action; exit 1 on a mismatch
    python -m wh_rl.replay traces/               # every *.mcap file of a folder

A file that cannot be used is one line naming it, and exit status 2.
"""

from __future__ import annotations

import argparse
import sys

from wh_rl.common.errors import UserError
from wh_rl.traces.reader import TraceError, check_trace, describe, find_traces, read_trace, show


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wh_rl.replay", description=__doc__.splitlines()[0])
    parser.add_argument("path", help="a trace file (.mcap) or a folder of them")
    parser.add_argument("--show", type=int, metavar="N", help="replay replication N in the terminal")
    parser.add_argument("--fps", type=float, default=10.0, help="animation frames per second (default 10: real time)")
    parser.add_argument("--no-animate", action="store_true", help="print only the final frame (the default off a terminal)")
    parser.add_argument("--check", action="store_true", help="replay every replication and compare; exit 1 on a mismatch")
    args = parser.parse_args(argv)
    if args.fps <= 0:
        parser.error(f"--fps {args.fps} must be positive")
    try:
        files, unfinished = find_traces(args.path)
        for partial in unfinished:
            print(f"note: skipping {partial}: unfinished trace (its writer was killed before finishing)", file=sys.stderr)
        if args.show is not None:
            if len(files) != 1:
                raise TraceError(f"{args.path}: --show needs one trace file, not a folder of {len(files)}")
            show(read_trace(files[0]), args.show, fps=args.fps, animate=sys.stdout.isatty() and not args.no_animate)
            return 0
        failed = False
        for file in files:
            trace = read_trace(file)
            print(describe(trace))
            if args.check:
                problems = check_trace(trace)
                for problem in problems:
                    print(f"check: {problem}")
                print(f"check: {file}: " + (f"{len(problems)} mismatches" if problems else
                                            f"all {len(trace.replications)} replications replay exactly"))
                failed |= bool(problems)
        return 1 if failed else 0
    except UserError as err:
        print(f"wh_rl.replay: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
