"""The operating system's reason for a failed write, when the writer could not give it.

foxglove-sdk's Rust MCAP writer reports a failed write as "MCAP error: I/O error from writing …" without the OS error
behind it. A technician needs to know *which* fault it was — the disk is full, the file outgrew a size limit, the file
or its folder went away — to fix it before the next run, so the recorder looks at the file and its disk after the fact.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
from pathlib import Path

#: Below this much free space a failed write is put down to a full disk (a chunk is ~1 MiB; one more did not fit).
FULL_DISK_MARGIN_BYTES = 4 << 20


def os_reason(path: Path, fd: int | None) -> str:
    """Name the likely OS-level cause of a failed write to ``path`` (open as ``fd``), or "" when none is seen."""
    if not path.parent.exists():
        return f"the folder {path.parent} no longer exists"
    if not path.exists():
        return f"the file {path.name} was removed while it was written"
    size = path.stat().st_size
    if sys.platform != "win32":
        import resource

        with contextlib.suppress(OSError, ValueError):
            soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
            if soft != resource.RLIM_INFINITY and size + FULL_DISK_MARGIN_BYTES > soft:
                return (f"the file reached this process's file-size limit ({soft} bytes, `ulimit -f`; the file has "
                        f"{size} bytes)")
    with contextlib.suppress(OSError):
        free = shutil.disk_usage(path.parent).free
        if free < FULL_DISK_MARGIN_BYTES:
            return f"the disk holding {path.parent} is full ({free} bytes free)"
    if fd is not None:
        with contextlib.suppress(OSError):
            os.fstat(fd)
            return ""
        return "the file's descriptor is no longer valid"
    return ""
