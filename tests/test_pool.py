"""The kernels' thread pool: every chunk runs once, in parallel, and errors come back."""

from __future__ import annotations

import threading
import time

import pytest

from vomkit import pool


def test_run_chunks_runs_each_chunk_once_on_several_threads(monkeypatch):
    seen: list[tuple[int, str]] = []
    lock = threading.Lock()

    def chunk(i: int) -> None:
        time.sleep(0.02)
        with lock:
            seen.append((i, threading.current_thread().name))

    pool.run_chunks(chunk, 3)
    assert sorted(i for i, _ in seen) == [0, 1, 2]
    threads = {name for i, name in seen}
    assert threading.current_thread().name in threads and len(threads) >= 2
    pool.run_chunks(chunk, 0)  # nothing to do
    assert len(seen) == 3


def test_run_chunks_waits_for_all_and_reraises():
    done = []

    def chunk(i: int) -> None:
        if i == 1:
            raise ValueError("chunk 1 failed")
        time.sleep(0.05)
        done.append(i)

    with pytest.raises(ValueError, match="chunk 1 failed"):
        pool.run_chunks(chunk, 3)
    assert sorted(done) == [0, 2]  # the others finished before the error came back

    def first(i: int) -> None:
        if i == 0:
            raise KeyError("zero")
        time.sleep(0.05)
        done.append(10 + i)

    with pytest.raises(KeyError):
        pool.run_chunks(first, 2)
    assert 11 in done  # chunk 1 was waited for, even though chunk 0 failed


@pytest.mark.parametrize("n", [0, 1, 2, 7, 100])
def test_split_covers_the_range_once_in_contiguous_parts(n, monkeypatch):
    monkeypatch.setattr(pool, "threads", lambda: 3)
    parts: list[tuple[int, int]] = []
    lock = threading.Lock()

    def kernel(a: int, b: int) -> None:
        with lock:
            parts.append((a, b))

    pool.split(n, kernel)
    parts.sort()
    assert parts[0][0] == 0 and parts[-1][1] == n
    assert all(b0 == a1 for (_, b0), (a1, _) in zip(parts, parts[1:], strict=False))
    assert len(parts) == max(1, min(3, n))


def test_interruptible_casts_in_rounds_the_same_image_and_stops_when_asked():
    import numpy as np

    import vomkit
    from vomkit.render import cast_scene
    from vomkit.scene import Scene

    volume = vomkit.sample(64)
    scene = Scene(size=(256, 256))  # 1024 tiles: ROUNDS pieces a thread
    plain, _ = cast_scene(volume, scene)
    asked: list[int] = []
    with pool.interruptible(lambda: asked.append(1) is not None):  # never stops, counts
        rounds, _ = cast_scene(volume, scene, normals=True)
    # before every piece but each thread's first (a thread may take none of them)
    pieces = pool.threads() * pool.ROUNDS
    assert pieces - pool.threads() <= len(asked) <= pieces - 1
    for name in ("color", "depth", "ids"):
        assert np.array_equal(getattr(rounds, name), getattr(plain, name)), name
    with pytest.raises(pool.Interrupted), pool.interruptible(lambda: True):
        cast_scene(volume, scene)
    assert pool.interrupt_check() is None  # the block is over: no check
    pool.check_interrupt()  # and nothing to raise


def test_run_pieces_runs_each_piece_once_and_the_free_thread_takes_the_rest():
    seen: list[tuple[int, int]] = []
    lock = threading.Lock()

    def piece(i: int) -> None:
        with lock:
            seen.append((i, threading.get_ident()))
        if i == 0:
            time.sleep(0.2)  # the thread that takes piece 0 is held up, as by another process

    pool.run_pieces(piece, 12, 2)
    assert sorted(i for i, _ in seen) == list(range(12))
    holder = next(t for i, t in seen if i == 0)
    assert len({t for _, t in seen}) == 2
    assert sum(t == holder for _, t in seen) <= 2  # a static split would give it 6


def test_run_pieces_checks_between_a_thread_s_pieces():
    done: list[int] = []
    with pytest.raises(pool.Interrupted):
        pool.run_pieces(done.append, 8, 1, check=lambda: len(done) >= 3)
    assert done == [0, 1, 2]
    pool.run_pieces(done.append, 0, 2)  # no pieces: nothing runs
    assert done == [0, 1, 2]
