"""One writer per directory: an exclusive flock on DIR/.lock, held while the writer runs.

The kernel drops a flock when its holder dies (kill -9 included), so a lock left by a killed
process is only a file and the next writer takes it over; there is no pid guessing. The file says
who holds it, for the message a second writer gets.
"""

from __future__ import annotations

import fcntl
import os
import socket
import sys
import time
from pathlib import Path

from voxtai.errors import VoxtaiError
from voxtai.files import check_output_dir

LOCK_NAME = ".lock"


class DirectoryLock:
    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "DirectoryLock":
        if self.held:
            return self
        check_output_dir(self.directory)  # a file in the way is one line naming it
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise VoxtaiError(f"{self.directory}: cannot create its lock file ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise VoxtaiError(f"{self.directory}: in use by {holder}; wait for it to end or stop it, "
                              f"then run again") from None
        who = (f"voxtai pid {os.getpid()} on {socket.gethostname()} since "
               f"{time.strftime('%Y-%m-%d %H:%M:%S')} ({' '.join(Path(a).name for a in sys.argv[:2])})")
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, who.encode() + b"\n", 0)
        except OSError:
            pass  # a full disk must not stop the lock itself; the message then says "another process"
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "DirectoryLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
