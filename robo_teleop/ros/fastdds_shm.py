"""Fast DDS shared-memory ports that a killed process left half-made.

A participant's shared-memory port is a boost.interprocess segment in
``/dev/shm/fastrtps_port<N>``. Its creator makes the file, sizes it, then
marks the header initialised; whoever opens an existing port waits, spinning,
until the file has a size and the mark says initialised. A process killed
between those steps (SIGKILL of a node still starting, on a loaded machine)
leaves a file that is never marked: the next participant given port N (the
same domain and participant index) then waits forever inside
``rclpy.create_node``, in C, deaf to SIGINT (a test run hangs in
``Node.__init__`` on a port whose header is still 0).

:func:`clear_orphaned_shm_ports` removes such files before a participant is
made (ros/runner.py, the test harness). A port being made right now is marked
within microseconds, so a file still unmarked after ``min_age_s`` is an orphan.
Only unmarked ports are touched: a live port, or one a dead listener left
marked, is Fast DDS's own to recover (its port watchdog does).
"""
from __future__ import annotations

import os
import re
import time
from pathlib import Path

SHM_DIR = Path('/dev/shm')
PORT_FILE = re.compile(r'fastrtps_port\d+')
# boost.interprocess managed segment header, a 32-bit word at offset 0:
# 0 uninitialised, 1 initialising, 2 initialised, 3 corrupted.
HEADER_INITIALISED, HEADER_CORRUPTED = 2, 3
MIN_AGE_S = 5.0


def orphaned_shm_ports(shm_dir: Path = SHM_DIR, *, min_age_s: float = MIN_AGE_S,
                       now: float | None = None) -> list[Path]:
    """The port files in ``shm_dir`` left unsized or unmarked for over ``min_age_s`` s.

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / 'fastrtps_port7411').write_bytes(bytes(64))          # never marked
    >>> _ = (d / 'fastrtps_port7413').write_bytes((2).to_bytes(4, 'little') + bytes(60))
    >>> [p.name for p in orphaned_shm_ports(d, min_age_s=0.0)]
    ['fastrtps_port7411']
    """
    now = time.time() if now is None else now
    try:
        entries = list(os.scandir(shm_dir))
    except OSError:          # no /dev/shm (not Linux): Fast DDS has no such ports either
        return []
    found = []
    for entry in entries:
        if not PORT_FILE.fullmatch(entry.name):
            continue
        try:
            if now - entry.stat().st_mtime < min_age_s:
                continue
            with open(entry.path, 'rb') as f:
                head = f.read(4)
        except OSError:      # gone meanwhile, or not ours to read
            continue
        state = int.from_bytes(head, 'little') if len(head) == 4 else None
        if state not in (HEADER_INITIALISED, HEADER_CORRUPTED):
            found.append(Path(entry.path))
    return sorted(found)


def clear_orphaned_shm_ports(shm_dir: Path = SHM_DIR, *, min_age_s: float = MIN_AGE_S
                             ) -> list[str]:
    """Remove the orphaned port files (:func:`orphaned_shm_ports`); their names.

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / 'fastrtps_port7411').write_bytes(b'')                # never sized
    >>> clear_orphaned_shm_ports(d, min_age_s=0.0), sorted(p.name for p in d.iterdir())
    (['fastrtps_port7411'], [])
    """
    removed = []
    for path in orphaned_shm_ports(shm_dir, min_age_s=min_age_s):
        try:
            path.unlink()
        except OSError:
            continue
        removed.append(path.name)
    return removed
