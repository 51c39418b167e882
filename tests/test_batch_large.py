"""Batches and turntables of a scan that does not fit one worker: each frame cast across all
the workers (in this process: brick by brick), the pictures those of ``vomkit.render`` in
one process, the small cases of the same batch rendered as before."""

from __future__ import annotations

import csv
import io
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vomkit
from vomkit.batch import Case, parse_views, render_batch, render_turntable, tasks
from vomkit.batch.large import bounded_map, place, rendered_size, sized_here
from vomkit.batch.runner import plan
from vomkit.batch.sortlast import render_distributed
from vomkit.cli import main
from vomkit.io._memory import rendered_bytes
from vomkit.scene import Scene

distributed = pytest.importorskip("distributed")

SIZE = (48, 48)
SCENE = Scene(size=SIZE)
#: Below the 96^3 phantom's rendered size (3.5 MB with its labels), above the 64^3 one's.
LIMIT = 2_000_000


def as_uint8(image: np.ndarray) -> np.ndarray:
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def png(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def results(folder: Path) -> dict[str, dict]:
    rows = csv.DictReader(io.StringIO((folder / "results.csv").read_text()))
    return {r["case"]: r for r in rows}


def assert_within_1e5(got: np.ndarray, want: np.ndarray) -> None:
    """The 8-bit image ``got`` is ``want`` (floats) to 1e-5: a level apart at most, and only
    where ``want`` lies within 1e-5 of a rounding step."""
    diff = np.abs(got.astype(int) - as_uint8(want))
    assert diff.max() <= 1
    x = np.clip(want, 0.0, 1.0)[diff > 0] * 255.0 + 0.5
    assert np.all(np.abs(x - np.round(x)) <= 255.0 * 1e-5)


@pytest.fixture(scope="module")
def scans(tmp_path_factory) -> Path:
    """The 96^3 phantom with its labels (large under LIMIT) and the 64^3 one (small)."""
    folder = tmp_path_factory.mktemp("scans")
    big = vomkit.sample(96)
    np.save(folder / "big.npy", big.data)
    np.save(folder / "big_labels.npy", big.labels)
    small = vomkit.sample(64)
    np.save(folder / "a.npy", small.data)
    np.save(folder / "b.npy", np.ascontiguousarray(small.data[:, ::-1]))
    return folder


@pytest.fixture(scope="module")
def client():
    """Two worker processes, one thread each, on 127.0.0.1; closed after the module."""
    from vomkit.batch.cluster import local_cluster

    with local_cluster(2) as cluster, distributed.Client(cluster) as c:
        c.wait_for_workers(2, timeout=120)
        yield c


def one_process(scans: Path, scene: Scene, name: str, labels: bool = False, structures=None):
    """``vomkit.render`` of the scan in memory, in this process (floats)."""
    path = scans / f"{name}.npy"
    volume = vomkit.load(path, labels=scans / f"{name}_labels.npy") if labels else vomkit.load(path)
    return vomkit.render(volume, tasks.case_scene(scene, volume, structures)).image


def cases(scans: Path) -> list[Case]:
    big = Case(name="big", scan=str(scans / "big.npy"), labels=str(scans / "big_labels.npy"),
               structures="2")  # fmt: skip
    return [
        big,
        Case(name="a", scan=str(scans / "a.npy")),
        Case(name="b", scan=str(scans / "b.npy")),
    ]


VIEWS = "front,120:20"
MANY_VIEWS = ",".join(str(azimuth) for azimuth in range(0, 360, 6))


def check_batch(scans: Path, out: Path, rows: dict, large_cast: str, large_worker) -> None:
    """The large case cast as ``large_cast``, equal to one process's picture; the small ones
    in memory on one process each, byte for byte one process's picture."""
    views = parse_views(VIEWS)
    big = rows["big"]
    assert big["status"] == "ok", big["message"]
    assert big["cast"] == large_cast and large_worker(big["worker"])
    assert big["outputs"] == "big-front.png;big-az120-el20.png"
    assert float(big["raycast_s"]) > 0 and float(big["seconds"]) >= float(big["raycast_s"])
    for view, name in zip(views, big["outputs"].split(";"), strict=True):
        want = one_process(scans, view.apply(SCENE), "big", labels=True, structures="2")
        assert_within_1e5(png(out / name), want)
    every = one_process(scans, views[0].apply(SCENE), "big", labels=True)
    assert (as_uint8(every) != png(out / "big-front.png")).any()  # the effects on 2 alone
    for case in ("a", "b"):
        row = rows[case]
        assert row["status"] == "ok" and row["cast"] == "memory", row
        assert row["worker"] != "all" and ":" in row["worker"]
        for view in views:
            want = as_uint8(one_process(scans, view.apply(SCENE), case))
            np.testing.assert_array_equal(png(out / f"{case}-{view.name}.png"), want)


@pytest.mark.cluster
def test_a_large_case_is_cast_across_all_workers_beside_the_small_ones(client, scans, tmp_path):
    def opened(forget: bool = False) -> list[str]:  # the scans a worker opened to cast bricks
        from vomkit.batch import sortlast

        paths = sorted(ref.path for ref in sortlast._OPENED)
        if forget:
            sortlast._OPENED.clear()
        return paths

    client.run(opened, True)
    result = render_batch(cases(scans), SCENE, tmp_path, client=client, views=parse_views(VIEWS),
                          memory_limit=LIMIT)  # fmt: skip
    assert result.failed == 0 and result.casts == {"workers": 1, "memory": 2}
    assert all(s >= 0 for s in result.warm_up_s.values())  # warmed up on a small scan
    rows = results(tmp_path)
    assert list(rows) == ["big", "a", "b"]
    check_batch(scans, tmp_path, rows, "workers", lambda w: w == "all")
    # both workers opened the large scan themselves, to cast their runs of its bricks
    found = client.run(opened)
    assert len(found) == 2 and all(p == [str(scans / "big.npy")] for p in found.values())
    # without the limit every case fits a worker: the same batch renders as before
    again = render_batch(cases(scans), SCENE, tmp_path / "fits", client=client,
                         views=parse_views(VIEWS))  # fmt: skip
    assert again.casts == {"memory": 3}
    assert results(tmp_path / "fits")["big"]["worker"] != "all"


def test_a_large_case_in_this_process_is_cast_brick_by_brick(scans, tmp_path, capsys):
    manifest = tmp_path / "m.csv"
    manifest.write_text(
        f"scan,labels,structures,out\n{scans / 'big.npy'},{scans / 'big_labels.npy'},2,big\n"
        f"{scans / 'a.npy'},,,a\n{scans / 'b.npy'},,,b\n"
    )
    out = tmp_path / "out"
    argv = ["batch", str(manifest), "-o", str(out), "--size", "48x48", "--views", VIEWS,
            "--workers", "0", "--memory-limit", "2MB"]  # fmt: skip
    assert main(argv) == 0
    assert "3 case(s) rendered (1 brick by brick, out of core)" in capsys.readouterr().err
    rows = results(out)
    check_batch(scans, out, rows, "bricks", lambda w: w.endswith(f":{os.getpid()}"))
    # bricks give the one-pass buffers bit for bit: the very bytes of the in-memory picture
    for name in rows["big"]["outputs"].split(";"):
        view = parse_views(VIEWS)[0 if name == "big-front.png" else 1]
        want = one_process(scans, view.apply(SCENE), "big", labels=True, structures="2")
        np.testing.assert_array_equal(png(out / name), as_uint8(want))


@pytest.mark.cluster
def test_turntable_of_a_large_scan_across_all_workers(client, scans, tmp_path):
    scan, labels = str(scans / "big.npy"), str(scans / "big_labels.npy")
    folder = tmp_path / "frames"
    result = render_turntable(scan, SCENE, str(folder) + "/", frames=6, elevation=10.0,
                              labels=labels, structures="2", client=client,
                              memory_limit=LIMIT)  # fmt: skip
    assert result.frames == 6 and result.cast == "workers"
    names = sorted(p.name for p in folder.iterdir())
    assert names == [f"frame-{i:05d}.png" for i in range(6)]
    volume = vomkit.load(scan, labels=labels)
    base = tasks.case_scene(SCENE, volume, "2")
    for i in reversed(range(6)):  # one by one, in the other order: the same frames
        scene = base.replace(camera=vomkit.Camera(azimuth=60.0 * i, elevation=10.0))
        alone = render_distributed(scan, scene, client, labels=labels, memory_limit=LIMIT)
        np.testing.assert_array_equal(png(folder / names[i]), as_uint8(alone.image))
        assert_within_1e5(png(folder / names[i]), vomkit.render(volume, scene).image)
    gif = tmp_path / "spin.gif"
    argv = ["turntable", scan, "--labels", labels, "--structures", "2", "-o", str(gif),
            "--frames", "6", "--elevation", "10", "--size", "48x48", "--memory-limit", "2MB",
            "--scheduler", client.scheduler.address, "-q"]  # fmt: skip
    assert main(argv) == 0
    with Image.open(gif) as im:
        assert im.n_frames == 6 and im.size == SIZE


def test_turntable_of_a_large_scan_in_this_process(scans, tmp_path, capsys):
    scan = str(scans / "big.npy")
    folder = tmp_path / "frames"
    argv = ["turntable", scan, "-o", str(folder) + "/", "--frames", "4", "--size", "48x48",
            "--workers", "0", "--memory-limit", "2MB"]  # fmt: skip
    assert main(argv) == 0
    assert "each brick by brick, out of core" in capsys.readouterr().err
    volume = vomkit.load(scan)
    for i in range(4):
        scene = SCENE.replace(camera=vomkit.Camera(azimuth=90.0 * i))
        want = as_uint8(vomkit.render(volume, scene).image)
        np.testing.assert_array_equal(png(folder / f"frame-{i:05d}.png"), want)


def test_the_size_comes_from_the_headers(scans, tmp_path, monkeypatch):
    big = str(scans / "big.npy")
    assert rendered_size(big) == rendered_bytes((96, 96, 96), 2)
    assert rendered_size(big, str(scans / "big_labels.npy")) == rendered_bytes((96,) * 3, 2) + 96**3
    assert rendered_size(Path(big).as_uri()) == rendered_bytes((96, 96, 96), 2)
    assert rendered_size(str(tmp_path / "missing.npy")) is None  # its case says why
    assert rendered_size("vomkit:phantom") is None
    assert not sized_here("https://example.org/ct.nii.gz")  # would be downloaded to size
    fifo = tmp_path / "pipe.npy"
    os.mkfifo(fifo)
    assert not sized_here(str(fifo))  # a pipe is read by its case alone

    todo = plan(cases(scans), SCENE, tmp_path, views=(parse_views("front")[0],), figure=False,
                caption=None, reader_options={}, scene_of=None, backend="cpu")  # fmt: skip
    placed = {j.case: j for j, _ in place(todo, None, "2MB")}
    assert placed["big"].cast == "bricks" and placed["big"].memory_limit == LIMIT
    assert placed["a"].cast == "memory" and placed["a"].memory_limit == LIMIT
    monkeypatch.setenv("VOMKIT_MEMORY_LIMIT", "3MB")  # the labels tip it over
    placed = {j.case: j for j, _ in place(todo, None)}
    assert placed["big"].cast == "bricks" and placed["a"].memory_limit == 3_000_000
    monkeypatch.setenv("VOMKIT_MEMORY_LIMIT", "1GB")
    assert {j.cast for j, _ in place(todo, None)} == {"memory"}


def test_a_header_read_past_its_time_is_left_behind():
    release = threading.Event()

    def size(item):
        if item == "stuck":
            release.wait(30)
        if item == "bad":
            raise OSError("unreadable")
        return len(item)

    t0 = time.monotonic()
    try:
        got = bounded_map(size, ["ab", "stuck", "abcd", "bad", "x"], 0.3)
    finally:
        release.set()
    assert got == [2, None, 4, None, 1]
    assert time.monotonic() - t0 < 10
    assert bounded_map(size, ["abc", "de"], None) == [3, 2]


def test_cli_memory_limit_is_checked(scans, tmp_path, capsys):
    argv = ["batch", str(scans / "a.npy"), "-o", str(tmp_path / "o"), "--workers", "0",
            "--memory-limit", "lots"]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--memory-limit" in err[0] and "lots" in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.cluster
def test_a_large_case_past_its_timeout_is_stopped_and_the_batch_goes_on(client, scans, tmp_path):
    """A large case past its time: its tasks cancelled, the small cases done as before."""
    # its own scene (512x512 at a twentieth of a voxel a step) and 60 views: a minute or more
    # here, past the 3 s limit on a machine many times faster; each task is a part of a frame
    (tmp_path / "fine.json").write_text(
        '{"size": [512, 512], "raycast_params": {"sample_distance": 0.05}}'
    )
    slow = Case(name="slow", scan=str(scans / "big.npy"), scene=str(tmp_path / "fine.json"))
    done: dict = {}
    batch = threading.Thread(target=lambda: done.update(result=render_batch(
        [slow, *cases(scans)[1:]], SCENE, tmp_path / "out", client=client,
        views=parse_views(MANY_VIEWS), memory_limit=LIMIT, case_timeout=3)))  # fmt: skip
    t0 = time.monotonic()
    batch.start()
    batch.join(timeout=240)
    assert not batch.is_alive(), "the batch did not finish"
    rows = done["result"].rows
    assert rows["slow"]["status"] == "error" and rows["slow"]["worker"] == "all"
    assert rows["slow"]["message"] == "stopped after 3 s (--case-timeout)"
    assert rows["a"]["status"] == rows["b"]["status"] == "ok"
    assert time.monotonic() - t0 < 120
    client.wait_for_workers(2, timeout=120)
    # the cluster still casts a large case whole
    again = render_batch(cases(scans)[:1], SCENE, tmp_path / "again", client=client,
                         views=parse_views(VIEWS), memory_limit=LIMIT)  # fmt: skip
    check_rows = results(tmp_path / "again")
    assert again.failed == 0 and check_rows["big"]["cast"] == "workers"
