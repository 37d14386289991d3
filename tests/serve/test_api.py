"""The JSON API of `rfdnet serve`, over real HTTP to a real server (conftest.server)."""

from __future__ import annotations

import contextlib
import io
import json
import socket
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest
import trimesh

from tests.serve.conftest import MAX_UPLOAD_MB, Server, demo_room

FAST = {"resolution": "32", "full_meshes": "1"}  # the coarsest grid, no simplification: seconds a room


def npy_bytes(points: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, points)
    return out.getvalue()


def ply_bytes(points: np.ndarray) -> bytes:
    return trimesh.PointCloud(points).export(file_type="ply")


def xyz_bytes(points: np.ndarray) -> bytes:
    out = io.StringIO()
    np.savetxt(out, points, fmt="%.5f")
    return out.getvalue().encode()


def predict(server: Server, name: str, data: bytes, **fields) -> httpx.Response:
    return httpx.post(server.url + "/api/predict", files={"file": (name, data)}, data={**FAST, **fields}, timeout=300)


def wait_idle(server: Server, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while httpx.get(server.url + "/api/health").json()["pending"]:
        assert time.monotonic() < deadline, "the server's queue did not empty"
        time.sleep(0.2)


def assert_detections(document: dict, name: str) -> None:
    assert document["version"] == 1
    assert document["input"] == name
    assert len(document["objects"]) >= 3  # the demo room holds a dozen pieces of furniture
    for obj in document["objects"]:
        assert 0 < obj["score"] <= 1  # the detection score (thresholded) times the mesh's agreement
        assert set(obj["box"]) == {"center", "size", "heading"}
        assert min(obj["box"]["size"]) > 0
        assert obj["mesh"].startswith("meshes/")


def test_page_and_scripts_are_served_from_the_package(server):
    page = httpx.get(server.url + "/")
    assert page.status_code == 200
    assert '<script src="/static/plotly.js">' in page.text
    assert "https://" not in page.text and "http://" not in page.text  # nothing from a CDN
    bundle = httpx.get(server.url + "/static/plotly.js")
    assert bundle.status_code == 200 and bundle.headers["content-type"].startswith("text/javascript")
    assert len(bundle.content) > 1_000_000
    assert httpx.get(server.url + "/docs").status_code == 404  # FastAPI's docs page would load a CDN


def test_three_formats_from_four_concurrent_clients(server):
    points = demo_room(20_000)
    uploads = [("room.npy", npy_bytes(points)), ("room.ply", ply_bytes(points)), ("room.xyz", xyz_bytes(points)),
               ("room-again.npy", npy_bytes(points))]
    before = server.job_folders()  # the page's jobs keep theirs
    with ThreadPoolExecutor(len(uploads)) as pool:
        answers = list(pool.map(lambda upload: predict(server, *upload), uploads))
    for (name, _), answer in zip(uploads, answers):
        assert answer.status_code == 200, answer.text
        assert_detections(answer.json(), name)
    # The same points in another format, or again, give the same objects.
    first = answers[0].json()["objects"]
    for answer in answers[1:]:
        objects = answer.json()["objects"]
        assert [o["class"] for o in objects] == [o["class"] for o in first]
        np.testing.assert_allclose([o["box"]["center"] for o in objects], [o["box"]["center"] for o in first], atol=0.02)
    assert server.job_folders() == before  # each answer sent, its files are gone


def test_page_jobs_are_queued_with_their_place_and_keep_their_files(server):
    points = demo_room(20_000)
    ids, positions = [], []
    for name in ("first.npy", "second.npy"):
        answer = httpx.post(server.url + "/api/jobs", files={"file": (name, npy_bytes(points))}, data=FAST)
        assert answer.status_code == 202, answer.text
        ids.append(answer.json()["id"])
        positions.append(answer.json()["position"])
    assert positions == [0, 1] or positions == [1, 2]  # the first one runs (or waits behind one) before it
    assert httpx.get(f"{server.url}/api/jobs/{ids[1]}").json()["state"] in ("queued", "running")
    wait_idle(server)
    for job_id in ids:
        status = httpx.get(f"{server.url}/api/jobs/{job_id}").json()
        assert status["state"] == "done" and status["error"] is None, status
        assert status["position"] == 0
        assert set(status["files"]) == {"detections.json", "scene.glb", "meshes.zip", "viewer.html", "render.png"}
        view = httpx.get(f"{server.url}/api/jobs/{job_id}/figure").json()
        objects = view["detections"]["objects"]
        meshes = [t for t in view["figure"]["data"] if t["type"] == "mesh3d"]
        assert len(meshes) == len(objects) > 0
        assert sorted(k for t in meshes for k in t["meta"]) == list(range(len(objects)))
        files = f"{server.url}/api/jobs/{job_id}/files"
        assert httpx.get(f"{files}/detections.json").json() == view["detections"]
        assert httpx.get(f"{files}/scene.glb").content[:4] == b"glTF"
        with zipfile.ZipFile(io.BytesIO(httpx.get(f"{files}/meshes.zip").content)) as zf:
            assert sorted(zf.namelist()) == sorted(o["mesh"] for o in objects)
        assert httpx.get(f"{files}/render.png").content[:8] == b"\x89PNG\r\n\x1a\n"
        assert httpx.get(f"{files}/secrets.txt").status_code == 404
    assert httpx.get(f"{server.url}/api/jobs/nosuchjob").status_code == 404


def test_demo_room_job_with_shape_samples(server):
    answer = httpx.post(server.url + "/api/jobs", data={"demo": "1", "shape_samples": "3", **FAST})
    assert answer.status_code == 202, answer.text
    wait_idle(server)
    job_id = answer.json()["id"]
    status = httpx.get(f"{server.url}/api/jobs/{job_id}").json()
    assert status["state"] == "done" and status["objects"] >= 3, status
    view = httpx.get(f"{server.url}/api/jobs/{job_id}/figure").json()
    assert all(0 <= o["shape_uncertainty"] <= 1 for o in view["detections"]["objects"])
    assert any(t["name"] == "shape hypotheses" for t in view["figure"]["data"])


def _mm(points):
    return npy_bytes(points * 1000)


BAD = [
    # (file name, bytes, form fields, status, a phrase of the error)
    ("scan.ply", b"not a point cloud at all", {}, 422, "scan.ply: not a PLY file"),
    ("scan.npy", b"\x93NUMPY garbage", {}, 422, "scan.npy"),
    ("scan.docx", b"PK\x03\x04", {}, 422, "unknown point cloud format '.docx'"),
    ("few.xyz", b"0 0 0\n1 1 1\n2 2 2\n", {}, 422, "needs at least"),
    ("mm.npy", None, {}, 422, "millimetres (rfdnet expects metres); send the field scale=0.001"),
    ("room.npy", None, {"resolution": "33"}, 400, "form field 'resolution'"),
    ("room.npy", None, {"score_threshold": "high"}, 400, "form field 'score_threshold': expected a number"),
    ("room.npy", None, {"up": "x"}, 400, "form field 'up'"),
    ("room.npy", None, {"colour": "red"}, 400, "unknown form field(s) colour"),
    ("room.npy", None, {"shape_samples": "1"}, 400, "form field 'shape_samples'"),
    ("room.npy", None, {"scale": "-1"}, 400, "form field 'scale': expected a number > 0"),
    ("room.npy", None, {"method": "best"}, 400, "form field 'method': expected one of weights, paper"),
    ("room.npy", None, {"demo": "1"}, 400, "unknown form field(s) demo"),  # the API takes scans only
]


@pytest.mark.parametrize("name, data, fields, status, phrase", BAD, ids=[f"{b[0]}-{b[3]}-{i}" for i, b in enumerate(BAD)])
def test_bad_input_gets_a_json_error(server, name, data, fields, status, phrase):
    points = demo_room(2_000)
    if data is None:
        data = _mm(points) if name == "mm.npy" else npy_bytes(points)
    answer = predict(server, name, data, **fields)
    assert answer.status_code == status, answer.text
    error = answer.json()["error"]
    assert phrase in error
    assert "\n" not in error and "Traceback" not in error and str(server.tmp) not in error
    assert httpx.get(server.url + "/api/health").json()["status"] == "ok"


def test_a_value_sent_as_a_file_and_another_site_s_page_are_refused(server):
    answer = httpx.post(server.url + "/api/jobs", files={"demo": ("demo.txt", b"1")}, data=FAST)
    assert answer.status_code == 400 and answer.json()["error"] == "form field 'demo' must be a value, not a file"
    answer = httpx.post(server.url + "/api/predict", files={"file": ("room.npy", npy_bytes(demo_room(2_000)))},
                        headers={"origin": "https://example.com"})
    assert answer.status_code == 403 and "another site" in answer.json()["error"]
    assert httpx.get(server.url + "/", headers={"host": "rebound.example.com"}).status_code == 400  # loopback only


def test_a_request_without_a_file_or_form(server):
    answer = httpx.post(server.url + "/api/predict", data=FAST)
    assert answer.status_code == 400 and "field 'file'" in answer.json()["error"]
    answer = httpx.post(server.url + "/api/predict", content=b"{}", headers={"content-type": "application/json"})
    assert answer.status_code == 400 and "multipart form" in answer.json()["error"]


def test_uploads_over_the_limit_are_refused(server):
    too_big = b"\0" * int((MAX_UPLOAD_MB + 0.5) * 1e6)
    answer = predict(server, "big.npy", too_big)  # says its length: refused before it is read
    assert answer.status_code == 413 and f"limit of {MAX_UPLOAD_MB:g} MB" in answer.json()["error"]

    def chunks():  # no Content-Length: refused once past the limit
        boundary_head = b'--x\r\nContent-Disposition: form-data; name="file"; filename="big.npy"\r\n\r\n'
        yield boundary_head
        for _ in range(int(MAX_UPLOAD_MB + 1)):
            yield b"\0" * 1_000_000
        yield b"\r\n--x--\r\n"

    before = server.job_folders()
    answer = httpx.post(server.url + "/api/predict", content=chunks(),
                        headers={"content-type": "multipart/form-data; boundary=x"}, timeout=60)
    assert answer.status_code == 413 and "limit" in answer.json()["error"]
    assert server.job_folders() == before


@contextlib.contextmanager
def _raw_post(server: Server, body: bytes, send: int):
    """A multipart /api/predict request of `body` sent up to its first `send` bytes; the client
    hangs up when the block ends."""
    host, port = server.url.removeprefix("http://").split(":")
    head = (f"POST /api/predict HTTP/1.1\r\nHost: {host}\r\nContent-Type: multipart/form-data; boundary=x\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode()
    with socket.create_connection((host, int(port))) as s:
        s.sendall(head + body[:send])
        yield


def _pending(server: Server) -> int:
    return httpx.get(server.url + "/api/health").json()["pending"]


def _until(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_clients_that_hang_up_leave_nothing_behind(server):
    data = npy_bytes(demo_room(20_000))
    body = (b'--x\r\nContent-Disposition: form-data; name="file"; filename="room.npy"\r\n\r\n' + data
            + b'\r\n--x\r\nContent-Disposition: form-data; name="resolution"\r\n\r\n32\r\n--x--\r\n')
    before = server.job_folders()
    with _raw_post(server, body, len(body) // 2):  # mid-upload
        time.sleep(0.3)
    # After the upload, waiting behind a page job: the hang-up takes it out of the queue at once,
    # while the page job still runs.
    page = httpx.post(server.url + "/api/jobs", data={"demo": "1", "resolution": "64", "full_meshes": "1"}).json()
    with _raw_post(server, body, len(body)):
        assert _until(lambda: _pending(server) == 2, 10)
    assert _until(lambda: _pending(server) == 1, 2)
    assert httpx.get(f"{server.url}/api/jobs/{page['id']}").json()["state"] in ("queued", "running")
    wait_idle(server)
    work = next(server.tmp.glob("rfdnet-serve-*"))
    assert server.job_folders() == sorted([*before, work / page["id"]])
    assert httpx.get(server.url + "/api/health").json() == {"status": "ok", "pending": 0}
    assert predict(server, "after.npy", data).status_code == 200  # still serving


def test_memory_returns_to_its_idle_level(server):
    data = npy_bytes(demo_room(80_000))
    assert predict(server, "warm.npy", data).status_code == 200
    idle = server.rss_kb()
    for k in range(2):
        assert predict(server, f"room{k}.npy", data).status_code == 200
    grown = server.rss_kb() - idle
    assert grown < 80_000, f"resident memory grew by {grown / 1000:.0f} MB over two rooms"


def test_server_log_has_no_tracebacks(server):
    assert "Traceback" not in server.log.read_text()


def test_detections_document_is_what_infer_writes(server, tmp_path):
    """The API's answer is the detections.json of `rfdnet infer` on the same scan."""
    from rfdnet.commands.infer import run_infer

    points = demo_room(20_000)
    scan = tmp_path / "room.npy"
    np.save(scan, points)
    run_infer(scan, tmp_path / "out", resolution=32, mesh_error_mm=0.0)
    expected = json.loads((tmp_path / "out" / "detections.json").read_text())
    answer = predict(server, "room.npy", npy_bytes(points))
    assert answer.json() == {**expected, "input": "room.npy"}
