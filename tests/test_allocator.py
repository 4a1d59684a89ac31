"""The C allocator calls (analysis/allocator.py), each in a fresh Python."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_THREADS = """
import sys, threading
sys.path.insert(0, {root!r})
import numpy as np
from analysis.allocator import limit_arenas

def vm_kb():
    for line in open("/proc/self/status"):
        if line.startswith("VmSize"):
            return int(line.split()[1])

done = limit_arenas(1) if sys.argv[1] == "one" else False
together = threading.Barrier(5)
held = []

def work():
    held.append(np.ones(4096))          # a malloc in this thread, all threads alive
    together.wait()
    together.wait()

before = vm_kb()
threads = [threading.Thread(target=work) for _ in range(4)]
for t in threads:
    t.start()
together.wait()
grown = vm_kb() - before
together.wait()
for t in threads:
    t.join()
print(done, grown)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux")
def test_limit_arenas_makes_threads_share_one_arena():
    """glibc reserves an arena (64 MiB of address space) for each thread that allocates
    while the others live; after limit_arenas(1) the four threads share the one there is."""
    grown = {}
    for mode in ("plain", "one"):
        out = subprocess.run([sys.executable, "-c", _THREADS.format(root=str(ROOT)), mode],
                             capture_output=True, text=True, check=True)
        done, kb = out.stdout.split()
        grown[mode] = (done, int(kb))
    assert grown["one"][0] == "True"
    # each thread's stack (8 MiB) is mapped either way; only the plain run adds arenas
    assert grown["plain"][1] - grown["one"][1] >= 3 * 64 * 1024, grown
