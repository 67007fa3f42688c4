"""The server keeps the memory a detection freed for the next one (glibc's malloc thresholds),
measured in a child process so this one's allocator stays as it was."""

from __future__ import annotations

import ctypes.util
import json
import subprocess
import sys

import pytest

CHILD = """
import ctypes, json
from service.serve.allocator import REUSE_BELOW_BYTES, reuse_freed_memory

class MallInfo2(ctypes.Structure):
    names = "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost"
    _fields_ = [(n, ctypes.c_size_t) for n in names.split()]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
libc.malloc.restype = ctypes.c_void_p
libc.malloc.argtypes = [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
size = REUSE_BELOW_BYTES // 2

def round_trip():
    block = libc.malloc(size)
    held = libc.mallinfo2()  # while the block is held: mapped (hblkhd) or in the heap (arena)
    libc.free(block)
    return {"mapped": held.hblkhd, "heap": held.arena, "heap_after_free": libc.mallinfo2().arena}

before = round_trip()
done = reuse_freed_memory()
print(json.dumps({"done": done, "size": size, "before": before, "after": round_trip()}))
"""


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or "libc.so" not in (ctypes.util.find_library("c") or ""),
    reason="glibc's allocator only",
)
def test_a_freed_detection_sized_block_stays_in_the_heap():
    out = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, check=True
    ).stdout
    result = json.loads(out)
    size, before, after = result["size"], result["before"], result["after"]
    assert result["done"]
    # glibc's defaults: a 32 MiB block is mapped, and unmapped on free
    assert before["mapped"] >= size and before["heap"] < size
    # tuned: it comes from the heap, which keeps it when freed
    assert after["mapped"] < size and after["heap"] >= size
    assert after["heap_after_free"] >= size
