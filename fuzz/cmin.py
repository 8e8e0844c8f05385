#!/usr/bin/env python3
"""Corpus minimisation as afl-cmin does it, over afl-showmap's directory mode
(afl-cmin 4.x's own scripts found no coverage with this persistent harness):
for every (edge, hit-count bucket) tuple the queue reaches, the smallest
input that reaches it; the union of those goes into corpus/<target>/, next
to the seeds (afl's copies of the seeds, `orig:`, are skipped).

    python3 fuzz/cmin.py TARGET [QUEUE]   (QUEUE: fuzz/out/TARGET/default/queue)

Needs afl-showmap on PATH or in AFL_PATH (cargo-afl's AFL++ build) and
fuzz/target/release/fuzz; prints how many inputs it kept and their bytes.
"""
import os, shutil, subprocess, sys, tempfile

here = os.path.dirname(os.path.abspath(__file__))
target = sys.argv[1]
queue = sys.argv[2] if len(sys.argv) > 2 else os.path.join(here, "out", target, "default", "queue")
showmap = shutil.which("afl-showmap", path=os.environ.get("AFL_PATH", "") + os.pathsep + os.environ["PATH"])
if showmap is None:
    raise SystemExit("afl-showmap not found: set AFL_PATH to cargo-afl's AFL++ bin directory")
with tempfile.TemporaryDirectory() as maps:
    subprocess.run(
        [showmap, "-i", queue, "-o", maps, "-t", "1000", "-m", "1024", "--",
         os.path.join(here, "target", "release", "fuzz"), target],
        check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        # one input per process: afl.rs's persistent loop would wait for more
        env=dict(os.environ, AFL_FUZZER_LOOPCOUNT="1"),
    )
    best = {}  # tuple -> (size, name)
    for name in sorted(os.listdir(maps)):
        path = os.path.join(queue, name)
        if not os.path.isfile(path) or "orig:" in name:
            continue
        size = os.path.getsize(path)
        with open(os.path.join(maps, name)) as f:
            for t in f.read().split():
                if t not in best or (size, name) < best[t]:
                    best[t] = (size, name)
keep = sorted({name for _, name in best.values()})
corpus = os.path.join(here, "corpus", target)
for name in keep:
    # afl's names (id:...,src:...,op:...) are long; the id and a short tag suffice
    short = name.split(",")[0]
    shutil.copyfile(os.path.join(queue, name), os.path.join(corpus, short))
print(f"{target}: kept {len(keep)} of {len(os.listdir(queue))} inputs, "
      f"{sum(os.path.getsize(os.path.join(queue, n)) for n in keep)} bytes")
