"""nodes.update_worker.UpdateWorker: in-order jobs on one thread, bounded queue, errors reported."""
import threading

import pytest

from hexo_motion.nodes.update_worker import UpdateWorker


def _worker(**kw):
    done, failed = [], []
    return UpdateWorker(done.append, failed.append, **kw), done, failed


def test_jobs_run_in_order_on_another_thread_and_results_reach_done():
    worker, done, failed = _worker(max_queue=50)
    caller = threading.get_ident()
    threads = []
    for k in range(50):
        assert worker.submit(lambda k=k: (threads.append(threading.get_ident()), k)[1])
    assert worker.drain(10.0)
    assert done == list(range(50)) and not failed
    assert set(threads) != {caller} and len(set(threads)) == 1
    assert worker.completed == 50 and worker.pending == 0
    assert worker.close(5.0)


def test_a_full_queue_refuses_and_nothing_is_lost_of_what_was_taken():
    worker, done, _ = _worker(max_queue=2)
    gate = threading.Event()
    assert worker.submit(lambda: gate.wait(10.0) and "first")     # running, held
    while worker.pending != 1 or not worker._busy:                 # (the worker has taken it)
        pass
    assert worker.submit(lambda: "second") and worker.submit(lambda: "third")
    assert not worker.submit(lambda: "refused")
    assert worker.refused == 1 and worker.pending == 3
    gate.set()
    assert worker.drain(10.0)
    assert done == ["first", "second", "third"]


def test_an_exception_is_reported_and_the_worker_goes_on():
    worker, done, failed = _worker()
    worker.submit(lambda: 1 / 0)
    worker.submit(lambda: "after")
    assert worker.drain(10.0)
    assert done == ["after"] and len(failed) == 1 and isinstance(failed[0], ZeroDivisionError)


def test_close_runs_what_is_queued_then_refuses_new_jobs():
    worker, done, _ = _worker()
    gate = threading.Event()
    worker.submit(lambda: gate.wait(10.0) and 1)
    worker.submit(lambda: 2)
    closer = threading.Thread(target=worker.close, args=(10.0,))
    closer.start()
    gate.set()
    closer.join(10.0)
    assert done == [1, 2]
    with pytest.raises(RuntimeError, match="after close"):
        worker.submit(lambda: 3)


def test_drain_times_out_while_a_job_runs():
    worker, _, _ = _worker()
    gate = threading.Event()
    worker.submit(lambda: gate.wait(10.0))
    assert not worker.drain(0.05)
    gate.set()
    assert worker.drain(10.0)


def test_max_queue_must_be_positive():
    with pytest.raises(ValueError, match="max_queue must be >= 1"):
        UpdateWorker(print, print, max_queue=0)
