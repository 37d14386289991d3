"""`rfdnet serve`: the web app on this machine (rfdnet.serve.app), served by uvicorn.

Loopback only unless --host names another address. It needs the `serve` extra (FastAPI, uvicorn,
python-multipart): `pip install 'rfdnet[serve]'`; `make install` includes it.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from rfdnet.api import load_model
from rfdnet.errors import InputError

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def run_serve(host: str = "127.0.0.1", port: int = 8000, weights: str | os.PathLike | None = None,
              device: str = "cpu", precision: str = "auto", max_upload_mb: float = 200.0) -> None:
    """Load the model, then serve the page and the API on host:port until interrupted."""
    try:
        import uvicorn

        from rfdnet.serve.app import LOOPBACK_HOSTS, create_app
    except ImportError as exc:
        raise InputError(f"rfdnet serve needs the serve extra ({exc.name} is missing): "
                         f"pip install 'rfdnet[serve]'") from None
    if not 0 < port < 65536:
        raise InputError(f"--port must be in 1..65535, got {port}")
    if not 0 < max_upload_mb < float("inf"):
        raise InputError(f"--max-upload-mb must be a number > 0, got {max_upload_mb}")
    model = load_model(weights, device, precision)
    work = Path(tempfile.mkdtemp(prefix="rfdnet-serve-"))
    try:
        app = create_app(model, work, max_upload_mb, allowed_hosts=LOOPBACK_HOSTS if host in LOOPBACK else None)
        where = f"[{host}]" if ":" in host else host
        note = "" if host in LOOPBACK else " (reachable from other machines)"
        print(f"rfdnet serve: http://{where}:{port}/{note}; Ctrl-C stops it", flush=True)
        uvicorn.run(app, host=host, port=port, log_level="warning")
    finally:
        shutil.rmtree(work, ignore_errors=True)
