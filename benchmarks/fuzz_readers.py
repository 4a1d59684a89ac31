"""Fuzz every reader of a file a person hands in: 10^4 malformed variants each (issue 15).

Each case mutates the reader's valid file (byte flips, truncation, another encoding,
deleted keys, wrong types, numbers as strings, NaN, huge values, words for numbers...:
``tests/_fuzz_readers.py``) and reads it: a reader must return or refuse the file with
its one-line error (exit code 2 on the command line), never raise anything else. Prints,
per reader, the cases, how many were read and refused, and the failures grouped by
their message (with one traceback each under ``--verbose``).

    .venv/bin/python benchmarks/fuzz_readers.py [--cases 10000] [--seed 0] [--reader NAME]
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests._fuzz_readers import READERS, available, mutate, prepare, run_case  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000, help="cases per reader (default 10^4)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reader", action="append", help="only this reader (repeatable)")
    ap.add_argument("--verbose", action="store_true", help="one traceback per failure kind")
    args = ap.parse_args()
    total_failures = 0
    print(f"{'reader':<20}{'cases':>7}{'read':>7}{'refused':>9}{'failures':>10}{'s':>7}")
    for name, reader in READERS.items():
        if args.reader and name not in args.reader:
            continue
        if not available(reader):
            print(f"{name:<20} skipped (its sample file is not here)")
            continue
        rnd = random.Random(f"{args.seed}:{name}")
        fast = "/dev/shm" if Path("/dev/shm").is_dir() else None   # a case writes a file
        with tempfile.TemporaryDirectory(dir=fast) as tmp:
            path, valid = prepare(reader, Path(tmp) / "case")
            counts, failures, details = Counter(), Counter(), {}
            t0 = time.perf_counter()
            for _ in range(args.cases):
                outcome = run_case(reader, path, valid, mutate(valid, reader.kind, rnd))
                if outcome.ok:
                    counts[outcome.what] += 1
                else:
                    failures[outcome.what] += 1
                    details.setdefault(outcome.what, outcome.detail)
            elapsed = time.perf_counter() - t0
        n_fail = sum(failures.values())
        total_failures += n_fail
        print(f"{name:<20}{args.cases:>7}{counts['read']:>7}{counts['refused']:>9}"
              f"{n_fail:>10}{elapsed:>7.1f}")
        for what, n in failures.most_common():
            print(f"    {n:>5} x {what}")
            if args.verbose:
                print("      " + details[what].replace("\n", "\n      "))
    print(f"failures in all: {total_failures}")
    return 1 if total_failures else 0


if __name__ == "__main__":
    sys.exit(main())
