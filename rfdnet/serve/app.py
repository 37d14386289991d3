"""The web app of `rfdnet serve` (FastAPI): one page, and the JSON API beside it.

Routes:
- `GET /`: the page (rfdnet/resources/serve/index.html) and `GET /static/plotly.js`, the vendored
  plotly.js bundle: nothing is loaded from elsewhere.
- `POST /api/predict` (contract): multipart form, the scan in field `file` and the options as form
  fields named like `rfdnet infer`'s flags (`up`, `scale`, `resolution`, `score_threshold`,
  `voxel_size`, `mesh_error_mm`, `full_meshes`, `shape_samples`, `method`); the answer is `rfdnet infer`'s detections.json
  (its `input` the uploaded file's name). Errors: `{"error": "..."}` with a 4xx status (400 bad
  input, 403 a request from another site's page, 413 too large, 422 a scan rfdnet cannot use, 429
  the queue full), 503 while the server stops, 500 a bug.
- `POST /api/jobs`: the same form (or `demo=1` for the demo room instead of a file) queued for the
  page -> 202 `{"id", "position"}`; `GET /api/jobs/{id}`: its state, stage and place in the queue;
  `GET /api/jobs/{id}/figure`: the 3D view (plotly JSON) and the objects; `GET
  /api/jobs/{id}/files/{name}`: detections.json, scene.glb, meshes.zip, viewer.html, render.png.
- `GET /api/health`: `{"status": "ok", "pending": n}`.

Uploads go to a folder of the job's own under the server's work folder and are removed with it;
a body over the size limit is refused from its Content-Length before it is read, or as soon as it
passes the limit. A POST whose Origin is another site is refused, so that a web page the user opens
elsewhere cannot send scans here (loopback servers also take only loopback Host names: no DNS
rebinding).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import functools
import json
import shutil
import zipfile
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import ClientDisconnect

from rfdnet.api import DEFAULT_MESH_ERROR_MM, DEFAULT_SCORE_THRESHOLD, Predictor, check_mesh_error
from rfdnet.commands.demo import DEMO_SEED, demo_room
from rfdnet.commands.infer import write_outputs
from rfdnet.data.io import read_points
from rfdnet.errors import InputError, first_line
from rfdnet.pipeline import METHODS
from rfdnet.serve.jobs import DONE, FAILED, STOPPING, Job, JobQueue, QueueFull
from rfdnet.viz.viewer import plotly_bundle, viewer_figure

DEFAULT_MAX_UPLOAD_MB = 200.0
SCAN_SUFFIXES = (".ply", ".obj", ".off", ".npy", ".npz", ".xyz", ".txt", ".csv", ".pcd")
RESULT_FILES = ("detections.json", "scene.glb", "meshes.zip", "viewer.html", "render.png")
OPTION_FIELDS = ("up", "scale", "resolution", "score_threshold", "voxel_size", "mesh_error_mm", "full_meshes",
                 "shape_samples", "method")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")
MAX_SHAPE_SAMPLES = 16  # each costs an eighth of a 32^3 mesh per object: more would hold the queue
_CHUNK = 1 << 20


@dataclasses.dataclass(frozen=True)
class PredictOptions:
    """The options of one request, as `rfdnet infer` takes them (its flags' names and defaults)."""

    up: str = "z"
    scale: float | None = None
    resolution: int | None = None
    score_threshold: float = DEFAULT_SCORE_THRESHOLD
    voxel_size: float | None = None
    mesh_error_mm: float = DEFAULT_MESH_ERROR_MM
    shape_samples: int = 0
    method: str = "weights"

    @classmethod
    def from_form(cls, form: Mapping[str, Any], extra: tuple[str, ...] = ()) -> "PredictOptions":
        """Options from form fields (strings); an empty field takes the default; `extra`: other
        fields the route reads itself. InputError names the field of a bad value."""
        allowed = (*OPTION_FIELDS, *extra)
        unknown = sorted(set(form) - set(allowed) - {"file"})
        if unknown:
            raise InputError(f"unknown form field(s) {', '.join(unknown)}; options: {', '.join(allowed)}")

        def text(name: str) -> str | None:
            return form_text(form, name)

        def number(name: str, kind: type = float) -> Any:
            value = text(name)
            if value is None:
                return None
            try:
                return kind(value)
            except ValueError:
                raise InputError(f"form field {name!r}: expected a number, got {value!r}") from None

        up = text("up") or "z"
        if up not in ("z", "y"):
            raise InputError(f"form field 'up': expected z or y, got {up!r}")
        resolution = number("resolution", int)
        if resolution not in (None, 32, 64, 128):
            raise InputError(f"form field 'resolution': expected 32, 64 or 128, got {resolution}")
        threshold = number("score_threshold")
        if threshold is not None and not 0.0 <= threshold <= 1.0:
            raise InputError(f"form field 'score_threshold': expected a number in [0, 1], got {threshold}")
        voxel_size = number("voxel_size")
        if voxel_size is not None and not 0.0 < voxel_size < float("inf"):
            raise InputError(f"form field 'voxel_size': expected a number of metres > 0, got {voxel_size}")
        samples = number("shape_samples", int) or 0
        if samples == 1 or not 0 <= samples <= MAX_SHAPE_SAMPLES:
            raise InputError(f"form field 'shape_samples': expected 0 (off) or 2..{MAX_SHAPE_SAMPLES}, got {samples}")
        mesh_error = number("mesh_error_mm")
        if (text("full_meshes") or "").lower() in ("1", "true", "yes", "on"):
            mesh_error = 0.0
        method = text("method") or "weights"
        if method not in METHODS:
            raise InputError(f"form field 'method': expected one of {', '.join(METHODS)}, got {method!r}")
        scale = number("scale")
        if scale is not None and not 0.0 < scale < float("inf"):
            raise InputError(f"form field 'scale': expected a number > 0 (0.001 for millimetres), got {scale}")
        options = cls(up=up, scale=scale, resolution=resolution,
                      score_threshold=DEFAULT_SCORE_THRESHOLD if threshold is None else threshold,
                      voxel_size=voxel_size, mesh_error_mm=DEFAULT_MESH_ERROR_MM if mesh_error is None else mesh_error,
                      shape_samples=samples, method=method)
        check_mesh_error(options.mesh_error_mm)
        return options


def form_text(form: Mapping[str, Any], name: str) -> str | None:
    """A form field's value stripped, None when absent or empty; InputError when it is a file."""
    value = form.get(name)
    if isinstance(value, UploadFile):
        raise InputError(f"form field {name!r} must be a value, not a file")
    return value.strip() if value is not None and value.strip() else None


class UploadTooLarge(Exception):
    """A request body passed the server's limit."""


class UploadLimit:
    """ASGI middleware: refuse request bodies over `limit` bytes, from Content-Length before reading
    or while reading one that does not say (413, JSON error)."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            response = JSONResponse({"error": _too_large(self.limit)}, status_code=413,
                                    headers={"Connection": "close"})
            return await response(scope, receive, send)
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise UploadTooLarge()
            return message

        return await self.app(scope, counted, send)


def _too_large(limit: int) -> str:
    return f"the upload is over this server's limit of {limit / 1e6:g} MB (rfdnet serve --max-upload-mb)"


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def _status_of(message: str) -> int:
    """400 for a malformed request, 422 for a scan rfdnet cannot use (unreadable, too few points, ...)."""
    return 400 if message.startswith(("form field", "unknown form field", "no file", "mesh error")) else 422


@functools.cache
def _demo_points() -> np.ndarray:
    return demo_room(DEMO_SEED)[0].points


def page_html() -> str:
    return (resources.files("rfdnet") / "resources" / "serve" / "index.html").read_text(encoding="utf-8")


def run_prediction(model: Predictor, job: Job, scan: Path | None, name: str, options: PredictOptions) -> dict:
    """A job's work: read the scan (or the demo room when `scan` is None), predict, write the files
    of `rfdnet infer` into job.result, zip the meshes, keep the 3D view as figure.json.
    -> the detections.json document."""
    job.stage = "reading the scan"
    if scan is None:
        points = _demo_points()
    else:
        try:
            points = read_points(scan, up=options.up, scale=options.scale)
        except InputError as exc:  # name the user's file, not the server's copy of it
            raise InputError(str(exc).replace(str(scan), name).replace("pass --scale ", "send the field scale=")) from None
    job.stage = f"detecting and reconstructing ({len(points):,} points)"
    objects = model.predict(points, resolution=options.resolution, score_threshold=options.score_threshold,
                            voxel_size=options.voxel_size, mesh_error_mm=options.mesh_error_mm,
                            shape_samples=options.shape_samples, method=options.method)
    job.stage = f"writing the files of {len(objects)} objects"
    title = f"{name}: {len(objects)} objects (detection score > {options.score_threshold:g})"
    write_outputs(job.result, False, name, points, objects, title)
    with zipfile.ZipFile(job.result / "meshes.zip", "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for mesh in sorted((job.result / "meshes").glob("*.ply")):
            zf.write(mesh, f"meshes/{mesh.name}")
    figure, summary = viewer_figure(points, objects, boxes_per_object=True)
    (job.folder / "figure.json").write_text(json.dumps({"figure": json.loads(figure.to_json()), "summary": summary}))
    return json.loads((job.result / "detections.json").read_text())


class ApiError(Exception):
    """A request the server refuses: `status` (4xx) and the one-line `message` of its JSON error."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def create_app(model: Predictor, work: Path, max_upload_mb: float = DEFAULT_MAX_UPLOAD_MB,
               keep: int = 8, allowed_hosts: tuple[str, ...] | None = None) -> FastAPI:
    """The app over a loaded model. work: a folder the server owns (uploads and results; removed
    when the app shuts down); keep: finished page jobs whose files stay downloadable;
    allowed_hosts: the Host names it answers (None: any; a loopback server takes LOOPBACK_HOSTS)."""
    limit = int(max_upload_mb * 1e6)
    queue = JobQueue(work, keep)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        yield
        queue.stop()

    # No /docs: FastAPI's docs page loads its scripts from a CDN, and this server works offline.
    app = FastAPI(title="rfdnet", docs_url=None, redoc_url=None, lifespan=lifespan)
    app.state.queue = queue
    app.add_middleware(UploadLimit, limit=limit)
    if allowed_hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(allowed_hosts))

    @app.exception_handler(ApiError)
    async def refused(request: Request, exc: ApiError) -> JSONResponse:
        return _error(exc.status, exc.message)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(exc.status_code, str(exc.detail))

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _error(400, "invalid request")

    @app.exception_handler(Exception)
    async def bug(request: Request, exc: Exception) -> JSONResponse:  # logged by uvicorn too
        return _error(500, f"internal error: {first_line(exc)} ({exc.__class__.__name__})")

    async def accept(request: Request, allow_demo: bool) -> Job:
        """Read the form, copy the upload into a new job folder, queue the job; ApiError if refused."""
        if queue.stopping:
            raise ApiError(503, STOPPING)
        origin = request.headers.get("origin")
        if origin is not None and origin.split("://", 1)[-1] != request.headers.get("host"):
            raise ApiError(403, f"a request from the page of another site ({origin}) is refused")
        extra = ("demo",) if allow_demo else ()
        try:
            async with request.form(max_files=1, max_fields=len(OPTION_FIELDS) + 2) as form:
                options = PredictOptions.from_form(form, extra)
                if allow_demo and (form_text(form, "demo") or "").lower() in ("1", "true", "on"):
                    scan, name = None, f"demo room (seed {DEMO_SEED})"
                    job_id, folder = queue.new_folder()
                else:
                    upload = form.get("file")
                    if not isinstance(upload, UploadFile) or not upload.filename:
                        raise InputError("no file: send the scan in multipart form field 'file'")
                    name = Path(upload.filename).name
                    suffix = Path(name).suffix.lower()
                    if suffix not in SCAN_SUFFIXES:
                        raise InputError(f"{name}: unknown point cloud format {suffix or '(no suffix)'!r}; "
                                         f"supported: {', '.join(SCAN_SUFFIXES)}")
                    job_id, folder = queue.new_folder()
                    scan = folder / "upload" / f"scan{suffix}"
                    try:
                        scan.parent.mkdir()
                        with scan.open("wb") as out:
                            while chunk := await upload.read(_CHUNK):
                                out.write(chunk)
                    except OSError as exc:
                        shutil.rmtree(folder, ignore_errors=True)
                        raise ApiError(507, f"the server could not store the upload: {first_line(exc)}") from None
                    except BaseException:
                        shutil.rmtree(folder, ignore_errors=True)
                        raise
        except UploadTooLarge:
            raise ApiError(413, _too_large(limit)) from None
        except ClientDisconnect:
            raise ApiError(400, "the client went away during the upload") from None
        except InputError as exc:
            raise ApiError(_status_of(str(exc)), first_line(exc)) from None
        except StarletteHTTPException as exc:  # starlette's word on a malformed multipart body
            raise ApiError(400, f"not a multipart form with the scan in field 'file' ({exc.detail})") from None
        except (AssertionError, KeyError, ValueError) as exc:
            raise ApiError(400, f"not a multipart form with the scan in field 'file' ({first_line(exc)})") from None
        try:
            return queue.submit(job_id, folder, lambda job: run_prediction(model, job, scan, name, options),
                                kept=allow_demo)
        except QueueFull:
            raise ApiError(429, f"{queue.max_pending} scans wait already; try again later") from None
        except RuntimeError:
            raise ApiError(503, STOPPING) from None

    def find(job_id: str) -> Job:
        job = queue.get(job_id)
        if job is None:
            raise ApiError(404, f"no job {job_id!r} (finished jobs are kept for the last {keep} only)")
        return job

    @app.get("/", response_class=HTMLResponse)
    async def page() -> HTMLResponse:
        return HTMLResponse(page_html())

    @app.get("/static/plotly.js")
    async def plotly_js() -> Response:
        return Response(plotly_bundle(), media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})

    @app.get("/api/health")
    async def health() -> dict:
        return {"status": "ok", "pending": queue.pending}

    @app.post("/api/predict")
    async def predict(request: Request) -> Response:
        job = await accept(request, allow_demo=False)
        while not job.done.is_set():
            if await request.is_disconnected():
                queue.cancel(job)
                return Response(status_code=499)
            await asyncio.sleep(0.05)
        queue.drop(job)
        if job.state == FAILED:
            return _error(_job_status(job.error), job.error)
        return JSONResponse(job.document)

    @app.post("/api/jobs", status_code=202)
    async def submit(request: Request) -> JSONResponse:
        job = await accept(request, allow_demo=True)
        return JSONResponse({"id": job.id, "position": queue.position(job)}, status_code=202)

    @app.get("/api/jobs/{job_id}")
    async def status(job_id: str) -> dict:
        job = find(job_id)
        return {
            "id": job.id, "state": job.state, "stage": job.stage, "position": queue.position(job),
            "seconds": round(job.seconds, 1), "error": job.error,
            "objects": None if job.document is None else len(job.document["objects"]),
            "files": list(RESULT_FILES) if job.state == DONE else [],
        }

    @app.get("/api/jobs/{job_id}/figure")
    async def figure(job_id: str) -> Response:
        job = find(job_id)
        if job.state != DONE:
            raise ApiError(409, f"job {job_id} is {job.state}: no view yet")
        try:
            view = json.loads((job.folder / "figure.json").read_text())
        except FileNotFoundError:  # pushed out by newer jobs since find()
            raise ApiError(404, f"no job {job_id!r} (finished jobs are kept for the last {keep} only)") from None
        return JSONResponse({**view, "detections": job.document})

    @app.get("/api/jobs/{job_id}/files/{name}")
    async def download(job_id: str, name: str) -> FileResponse:
        job = find(job_id)
        if name not in RESULT_FILES:
            raise ApiError(404, f"no file {name!r}; files: {', '.join(RESULT_FILES)}")
        if job.state != DONE:
            raise ApiError(409, f"job {job_id} is {job.state}: no files yet")
        if not (job.result / name).is_file():  # pushed out by newer jobs since find()
            raise ApiError(404, f"no job {job_id!r} (finished jobs are kept for the last {keep} only)")
        return FileResponse(job.result / name, filename=name)

    return app


def _job_status(error: str) -> int:
    if error == STOPPING:
        return 503
    return 500 if error.startswith("internal error") else _status_of(error)
