"""The established TCP connections of processes, from the kernel's own tables (/proc/net/tcp and
/proc/PID/fd): who dialled whom, whatever the processes believe."""

from __future__ import annotations

import os
import pathlib

#: /proc/net/tcp's state code of an established connection
ESTABLISHED = "01"


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    fd_dir = pathlib.Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def dialled_ports(pid: int) -> list[int]:
    """The remote ports of the established TCP connections process ``pid`` holds, each as often as it
    holds one (the connections it dialled show the listener's port; accepted ones an ephemeral one)."""
    inodes = _socket_inodes(pid)
    ports = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = pathlib.Path(table).read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for line in lines:
            f = line.split()
            # sl local_address rem_address st tx:rx tr:when retrnsmt uid timeout inode
            if f[3] == ESTABLISHED and f[9] in inodes:
                ports.append(int(f[2].rsplit(":", 1)[1], 16))
    return ports


def links_between(pids: dict[int, int], listen_ports: dict[int, int]) -> dict[tuple[int, int], int]:
    """For every pair of the processes (``pids``: name -> pid, ``listen_ports``: name -> the port
    it listens on), how many established connections one of them dialled to the other."""
    dialled = {name: dialled_ports(pid) for name, pid in pids.items()}
    names = sorted(pids)
    return {(a, b): dialled[a].count(listen_ports[b]) + dialled[b].count(listen_ports[a])
            for i, a in enumerate(names) for b in names[i + 1:]}
