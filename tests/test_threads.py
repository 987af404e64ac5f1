import threading

import pytest

from clearlane import threads


@pytest.fixture
def limit():
    before = threads.thread_limit()
    yield threads.set_threads
    threads.set_threads(before)


def test_thread_map_keeps_order_and_spreads_over_threads(limit):
    limit(2)
    barrier = threading.Barrier(2, timeout=10)

    def work(x):
        barrier.wait()  # only passes when two calls run at once
        return x * x, threading.current_thread().name

    out = threads.thread_map(work, [3, 1, 2, 5])
    assert [v for v, _ in out] == [9, 1, 4, 25]
    assert all(name.startswith("clearlane-map") for _, name in out)


def test_thread_map_runs_inline_on_one_thread_or_one_item(limit):
    here = threading.current_thread().name
    limit(1)
    assert threads.thread_map(lambda x: threading.current_thread().name, [1, 2]) == [here] * 2
    limit(None)
    assert threads.thread_map(lambda x: threading.current_thread().name, [1]) == [here]
    assert threads.thread_map(str, []) == []


def test_thread_map_raises_what_a_call_raised(limit):
    limit(2)

    def bad(x):
        if x == 2:
            raise ValueError("two")
        return x

    with pytest.raises(ValueError, match="two"):
        threads.thread_map(bad, [1, 2, 3])


def test_codecs_run_on_one_thread_on_two_cores_and_follow_the_cap(limit, monkeypatch, samples):
    from clearlane.io.sources import VideoReader

    limit(None)
    monkeypatch.setattr(threads, "usable_cores", lambda: 2)
    assert threads.codec_threads() == 1
    reader = VideoReader(samples / "udacity_clip.mp4")
    assert reader._stream.codec_context.thread_count == 1
    reader.close()
    monkeypatch.setattr(threads, "usable_cores", lambda: 8)
    assert threads.codec_threads() is None  # the codec's own choice
    limit(3)
    assert threads.codec_threads() == 3
