"""Long byte-level fuzz run of every troughscan reader, one subprocess per batch.

Each case corrupts one valid small seed file (truncation, bit flip, byte insertion/deletion/
overwrite, a header number edited as text or as binary; see ``tests/io/fuzz_cases.py``) and reads
it. A reader must return or raise a ``TroughscanError``; any other exception is counted by type
(with the first examples), and a batch process that dies (abort, segfault, kill) or stalls is
counted as an abort or a hang of the case it was running, and the run resumes after it.

    python benchmarks/fuzz_readers.py --cases 20000            # all readers, cases dealt round-robin
    python benchmarks/fuzz_readers.py --cases 2000 --targets e57 las --json out.json

Cases are deterministic in ``--seed``: case ``i`` is the same corruption of the same reader in
every run, so a failure is reproduced with ``--worker --start i --count 1``.
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "io"))

from fuzz_cases import KINDS, build_corpus, run_case  # noqa: E402


def case_parameters(seed: int, i: int, names: list) -> tuple:
    """``(target name, kind, pos, value, length)`` of case ``i``."""
    rng = random.Random(seed * 1_000_003 + i)
    pos = rng.randrange(512) if rng.random() < 0.5 else rng.randrange(1 << 20)  # headers more often
    return names[i % len(names)], rng.choice(KINDS), pos, rng.randrange(256), rng.randrange(64)


def worker(folder: Path, seed: int, start: int, count: int, names: list) -> None:
    """Run cases ``start … start+count-1``; one JSON line before (``"run"``) and after each."""
    targets = {t.name: t for t in build_corpus(folder)}
    seeds = {n: (folder / targets[n].filename).read_bytes() for n in names}
    for i in range(start, start + count):
        name, kind, pos, value, length = case_parameters(seed, i, names)
        print(json.dumps({"run": i}), flush=True)
        try:
            result = run_case(targets[name], seeds[name], folder, kind, pos, value, length)
            out = {"i": i, "result": result}
        except Exception as exc:  # the failures this run is looking for
            out = {"i": i, "unexpected": type(exc).__name__, "message": str(exc)[:300], "where": _where(exc)}
        print(json.dumps(out), flush=True)


def _where(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    frames = [f for f in tb if "troughscan" in f.filename] or tb
    f = frames[-1]
    return f"{Path(f.filename).name}:{f.lineno} {f.name}"


def run(args) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="troughscan_fuzz_"))
    names = [t.name for t in build_corpus(folder)]
    if args.targets:
        unknown = set(args.targets) - set(names)
        if unknown:
            raise SystemExit(f"unknown targets {sorted(unknown)}; known: {' '.join(names)}")
        names = [n for n in names if n in args.targets]
    results = collections.Counter()
    unexpected = collections.Counter()
    examples: dict = {}
    aborts, hangs = [], []
    per_target = collections.defaultdict(collections.Counter)
    t0 = time.perf_counter()
    i = 0
    while i < args.cases:
        count = min(args.batch, args.cases - i)
        cmd = [sys.executable, "-X", "faulthandler", __file__, "--worker", "--folder", str(folder)]
        cmd += ["--seed", str(args.seed), "--start", str(i), "--count", str(count), "--targets", *names]
        running, done = None, set()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.batch_timeout)
            code, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
        except subprocess.TimeoutExpired as exc:
            code, stderr = "timeout", (exc.stderr or b"").decode(errors="replace") if exc.stderr else ""
            stdout = (exc.stdout or b"").decode(errors="replace") if isinstance(exc.stdout, bytes) else exc.stdout or ""
        for line in stdout.splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if "run" in rec:
                running = rec["run"]
                continue
            done.add(rec["i"])
            name = case_parameters(args.seed, rec["i"], names)[0]
            if "result" in rec:
                results[rec["result"]] += 1
                per_target[name][rec["result"]] += 1
            else:
                key = f"{rec['unexpected']} at {rec['where']}"
                unexpected[key] += 1
                per_target[name]["UNEXPECTED " + rec["unexpected"]] += 1
                examples.setdefault(key, []).append([rec["i"], name, rec["message"]])
        if code != 0:
            bad = running if running is not None and running not in done else i + len(done)
            what = {"case": bad, "target": case_parameters(args.seed, bad, names), "code": code}
            what["stderr"] = stderr[-800:]
            (hangs if code == "timeout" else aborts).append(what)
            i = bad + 1
        else:
            i += count
        if not args.quiet:
            n = sum(results.values()) + sum(unexpected.values())
            print(
                f"{n:6d} cases  {time.perf_counter() - t0:7.1f} s  unexpected {sum(unexpected.values())}  "
                f"aborts {len(aborts)}  hangs {len(hangs)}",
                flush=True,
            )
    summary = {
        "cases": sum(results.values()) + sum(unexpected.values()) + len(aborts) + len(hangs),
        "seconds": round(time.perf_counter() - t0, 1),
        "seed": args.seed,
        "targets": names,
        "results": dict(results),
        "unexpected": dict(unexpected),
        "examples": {k: v[:3] for k, v in examples.items()},
        "aborts": aborts,
        "hangs": hangs,
        "per_target": {k: dict(v) for k, v in per_target.items()},
    }
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=20_000, help="number of corrupted files to read (default 20000)")
    p.add_argument("--batch", type=int, default=500, help="cases per subprocess (default 500)")
    p.add_argument("--batch-timeout", type=float, default=900.0, help="seconds before a batch counts as hung")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--targets", nargs="*", help="reader names (default: all)")
    p.add_argument("--json", help="write the summary here")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--folder", help=argparse.SUPPRESS)
    p.add_argument("--start", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(Path(args.folder), args.seed, args.start, args.count, args.targets)
        return 0
    summary = run(args)
    text = json.dumps(summary, indent=1)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(json.dumps({k: summary[k] for k in ("cases", "seconds", "results", "unexpected")}, indent=1))
    print(f"aborts: {len(summary['aborts'])}, hangs: {len(summary['hangs'])}")
    for k, v in summary["examples"].items():
        print(f"  {k}: e.g. case {v[0][0]} ({v[0][1]}): {v[0][2][:160]}")
    return 0 if not (summary["unexpected"] or summary["aborts"] or summary["hangs"]) else 1


if __name__ == "__main__":
    sys.exit(main())
