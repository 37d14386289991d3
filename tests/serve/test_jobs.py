"""The server's job queue on its own: order, places, what is kept, cancelling and stopping."""

import threading

import pytest

pytest.importorskip("fastapi", reason="rfdnet serve needs the serve extra")

from rfdnet.errors import InputError  # noqa: E402
from rfdnet.serve.jobs import DONE, FAILED, QUEUED, STOPPING, JobQueue, QueueFull  # noqa: E402


def gate():
    """A job's run that waits until released, and the event that releases it."""
    release = threading.Event()

    def run(job):
        release.wait(10)
        return {"objects": []}

    return run, release


def submit(queue, run, kept=True):
    job_id, folder = queue.new_folder()
    (folder / "upload").mkdir()
    (folder / "upload" / "scan.npy").write_bytes(b"x")
    return queue.submit(job_id, folder, run, kept=kept)


def test_jobs_run_in_order_with_their_places(tmp_path):
    queue = JobQueue(tmp_path / "work")
    run, release = gate()
    first, second, third = submit(queue, run), submit(queue, run), submit(queue, run)
    assert [queue.position(j) for j in (second, third)] == [1, 2]
    assert queue.pending == 3
    release.set()
    third.done.wait(10)
    assert [j.state for j in (first, second, third)] == [DONE, DONE, DONE]
    assert queue.position(third) == 0 and queue.pending == 0
    assert not (third.folder / "upload").exists() and third.folder.exists()  # the upload goes, results stay
    queue.stop()
    assert not (tmp_path / "work").exists()


def test_api_answers_do_not_push_page_results_out(tmp_path):
    queue = JobQueue(tmp_path / "work", keep=1)
    page = submit(queue, lambda job: {"objects": []})
    page.done.wait(10)
    for _ in range(3):
        api = submit(queue, lambda job: {"objects": []}, kept=False)
        api.done.wait(10)
        queue.drop(api)
        assert not api.folder.exists()
    assert queue.get(page.id) is page and page.folder.exists()
    newer = submit(queue, lambda job: {"objects": []})
    newer.done.wait(10)
    assert queue.get(page.id) is None and not page.folder.exists()  # keep=1 page jobs
    queue.stop()


def test_bad_input_fails_the_job_not_the_worker(tmp_path):
    queue = JobQueue(tmp_path / "work")

    def bad(job):
        raise InputError("scan.ply: not a PLY file")

    def bug(job):
        raise ZeroDivisionError("division by zero")

    failed, broken, fine = submit(queue, bad), submit(queue, bug), submit(queue, lambda job: {"objects": []})
    fine.done.wait(10)
    assert (failed.state, failed.error) == (FAILED, "scan.ply: not a PLY file")
    assert broken.state == FAILED and broken.error == "internal error: division by zero (ZeroDivisionError)"
    assert fine.state == DONE
    queue.stop()


def test_cancel_drops_a_waiting_job_at_once_and_a_running_one_when_it_ends(tmp_path):
    queue = JobQueue(tmp_path / "work")
    run, release = gate()
    running, waiting = submit(queue, run), submit(queue, run)
    queue.cancel(waiting)
    assert queue.get(waiting.id) is None and not waiting.folder.exists() and queue.pending == 1
    queue.cancel(running)
    release.set()
    running.done.wait(10)
    assert queue.get(running.id) is None and not running.folder.exists()
    queue.stop()


def test_a_full_queue_refuses_and_stopping_fails_the_waiting(tmp_path):
    queue = JobQueue(tmp_path / "work", max_pending=2)
    run, release = gate()
    running, waiting = submit(queue, run), submit(queue, run)
    with pytest.raises(QueueFull):
        submit(queue, run)
    assert len(list((tmp_path / "work").iterdir())) == 2  # the refused job's folder is gone
    stopper = threading.Thread(target=queue.stop)
    stopper.start()
    waiting.done.wait(10)
    assert (waiting.state, waiting.error) == (FAILED, STOPPING) and queue.position(waiting) == 0
    assert running.state != QUEUED
    release.set()
    stopper.join(10)
    assert running.state == DONE and not (tmp_path / "work").exists()
    with pytest.raises(RuntimeError, match="stopping"):
        queue.submit("late", tmp_path / "late", run)


def test_the_method_field_reaches_the_options_as_infer_s_flag():
    from rfdnet.serve.app import PredictOptions

    assert PredictOptions.from_form({}).method == "weights"
    assert PredictOptions.from_form({"method": "paper"}).method == "paper"
