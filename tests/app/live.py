"""A real ``fieldscope explore`` process on a free loopback port, for the tests that meet it as a user does."""

from __future__ import annotations

import contextlib
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from dataclasses import dataclass, field


@dataclass
class Explorer:
    """A running explorer: its port, the address it printed (with the token), and its output so far."""

    proc: subprocess.Popen
    port: int
    url: str
    output: list[str] = field(default_factory=list)

    @property
    def token(self) -> str | None:
        match = re.search(r"token=([A-Za-z0-9_-]+)", self.url)
        return match and match.group(1)

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/ws" + (f"?token={self.token}" if self.token else "")

    def log(self) -> str:
        """Everything the process has printed (stdout and stderr)."""
        return "".join(self.output)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def explorer(args: list[str], timeout: float = 120.0, launcher: list[str] = ()):
    """``fieldscope explore ARGS --port P --no-browser`` until the block ends; waits until the page answers.
    ``launcher`` goes before the command (``mpirun -n 3``: the explorer over MPI ranks)."""
    port = free_port()
    cmd = [*launcher, sys.executable, "-m", "fieldscope.cli", "explore", *args, "--port", str(port), "--no-browser"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    output: list[str] = []
    try:
        first = proc.stdout.readline()
        output.append(first)
        match = re.search(r"http://\S+", first)
        assert match, f"the explorer printed no address: {first!r}"
        threading.Thread(target=lambda: output.extend(iter(proc.stdout.readline, "")), daemon=True).start()
        server = Explorer(proc, port, match.group(0), output)
        deadline = time.monotonic() + timeout
        while True:
            try:
                urllib.request.urlopen(server.url, timeout=5).read()
                break
            except OSError:
                assert time.monotonic() < deadline and proc.poll() is None, server.log()
                time.sleep(0.2)
        yield server
    finally:
        proc.terminate()
        proc.wait(10)
