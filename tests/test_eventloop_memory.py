"""skynet.eventloop.run leaves no photo-sized buffer resident once it is freed."""

from __future__ import annotations

import subprocess
import sys

# A process that holds a 4.5 MB photo three times over (read, decoded, sent), frees it, and again,
# as the agent's forwarder does while the RCU is away; then prints how much anonymous memory it
# holds above what it held before (kB). A small buffer allocated in between stays alive (as the
# agent's log records and messages do), so the heap cannot give back its top either. ``unmapped`` says whether skynet.eventloop sets the
# allocator's threshold first (as eventloop.run does) or leaves glibc's own.
CHILD = """
import asyncio, sys
from skynet import eventloop

def rss_anon_kb():
    for line in open("/proc/self/status"):
        if line.startswith("RssAnon:"):
            return int(line.split()[1])

async def main():
    before = rss_anon_kb()
    kept = []
    for _ in range(5):
        payload = bytes(4_500_000) + b"x"     # the file read
        jpeg = payload[1:]                     # the decoded photo's JPEG
        sent = bytearray(payload)              # the copy handed to the mesh
        kept.append(bytes(4000) + b"y")        # a log record, allocated meanwhile, still alive
        del payload, jpeg, sent
        await asyncio.sleep(0)
    print(rss_anon_kb() - before)

if sys.argv[1] == "unmapped":
    eventloop.run(main())
else:
    asyncio.run(main())
"""


def held_kb(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, timeout=60, check=True)
    return int(out.stdout.split()[-1])


def test_photo_sized_buffers_go_back_to_the_system_when_freed():
    # glibc's own threshold rises to the first freed 4.5 MB buffer, and the later ones stay in
    # the heap: about three photos' worth (13 MB) resident. With the threshold fixed, each is
    # unmapped when freed: what remains is the interpreter's own small change (< 1 MB)
    default, unmapped = held_kb("default"), held_kb("unmapped")
    assert default > 9_000, f"the control case kept only {default} kB: the test no longer shows the effect"
    assert unmapped < 1_000, unmapped
