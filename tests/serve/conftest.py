"""A real `rfdnet serve` (the shipped weights) on a free loopback port, for the tests of this folder.

The server runs in its own process with TMPDIR pointed at a folder of the test's, so that the tests
can see every file it writes; stopping it (SIGINT, as Ctrl-C) must leave that folder empty.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

pytest.importorskip("fastapi", reason="rfdnet serve needs the serve extra")

MAX_UPLOAD_MB = 4.0


@dataclasses.dataclass
class Server:
    url: str
    process: subprocess.Popen
    tmp: Path  # the server's TMPDIR: its work folder lies here
    log: Path

    def rss_kb(self) -> int:
        """Resident memory of the server process, in kB."""
        for line in Path(f"/proc/{self.process.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        raise AssertionError("no VmRSS line")

    def job_folders(self) -> list[Path]:
        """The job folders in the server's work folder."""
        return sorted(job for work in self.tmp.glob("rfdnet-serve-*") for job in work.iterdir())


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def demo_room(num_points: int = 80_000) -> np.ndarray:
    """The demo room (the one `rfdnet demo` and the page's demo button use), (num_points, 3) float32."""
    from rfdnet.serve.app import _demo_points

    points = _demo_points()
    keep = np.random.default_rng(0).choice(len(points), num_points, replace=False) if num_points < len(points) else slice(None)
    return np.ascontiguousarray(points[keep], dtype=np.float32)


@pytest.fixture(scope="session")
def server(tmp_path_factory) -> Server:
    tmp = tmp_path_factory.mktemp("serve-tmp")
    log = tmp_path_factory.mktemp("serve-log") / "server.log"
    port = free_port()
    command = [str(Path(sys.executable).with_name("rfdnet")), "serve", "--port", str(port),
               "--max-upload-mb", str(MAX_UPLOAD_MB)]
    with log.open("w") as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "TMPDIR": str(tmp)})
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 180
    while True:
        try:
            if httpx.get(url + "/api/health", timeout=5).status_code == 200:
                break
        except httpx.TransportError:
            pass
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            pytest.fail(f"rfdnet serve did not start: {log.read_text()[-2000:]}")
        time.sleep(0.5)
    yield Server(url, process, tmp, log)
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        raise
    left = sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*"))
    assert left == [], f"rfdnet serve left files behind: {left[:10]}"
