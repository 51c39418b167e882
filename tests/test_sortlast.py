"""One volume across a Dask cluster: runs of bricks cast on the workers and composited
sort-last give the picture of one process, also when a worker is lost."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

import vomkit
from vomkit.batch.sortlast import Part, Report, over, render_distributed
from vomkit.camera import Camera
from vomkit.params import HaloParams, RaycastParams, VicinityParams

distributed = pytest.importorskip("distributed")
pytestmark = pytest.mark.cluster

#: Splits the 96^3 phantom into 27 bricks on the workers.
TINY = 5_000_000


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scan")
    vol = vomkit.sample(96)
    np.save(folder / "ct.npy", vol.data)
    np.save(folder / "labels.npy", vol.labels)
    return str(folder / "ct.npy"), str(folder / "labels.npy")


@pytest.fixture(scope="module")
def client():
    from vomkit.batch.cluster import local_cluster

    with local_cluster(2) as cluster, distributed.Client(cluster) as c:
        c.wait_for_workers(2, timeout=120)
        yield c


def _one_process(files, scene):
    volume = vomkit.io.load(files[0], labels=files[1])
    return vomkit.render(volume, scene)


def _same(want, got):
    assert np.array_equal(want.depth, got.depth)
    assert np.array_equal(want.ids, got.ids)
    # colours: the runs' parts are summed in another order than one pass adds its samples
    np.testing.assert_allclose(got.color, want.color, rtol=0, atol=1e-6)
    np.testing.assert_allclose(got.image, want.image, rtol=0, atol=1e-5)
    if want.normal is not None:
        np.testing.assert_allclose(got.normal, want.normal, rtol=0, atol=1e-5)


SCENES = [
    vomkit.Scene(size=(80, 64), camera=Camera(azimuth=30, elevation=15),
                 transfer_function="ct-bone"),
    vomkit.Scene(size=(64, 64), camera=Camera(azimuth=200, projection="orthographic"),
                 transfer_function="ct-skin-bone",
                 vicinity=VicinityParams(operator="vom-volume", size_mm=10.0),
                 halo=HaloParams(structures=(2,), color=(0.9, 0.1, 0.1))),
    vomkit.Scene(size=(72, 56), camera=Camera(azimuth=95, elevation=-30, zoom=1.8),
                 transfer_function="ct-skin-bone",
                 raycast_params=RaycastParams(opacity_threshold=0.5, termination=0.9),
                 crop=(-60.0, 10.0, -60.0, 60.0, -60.0, 60.0)),
]  # fmt: skip


@pytest.mark.parametrize("scene", SCENES, ids=range(len(SCENES)))
@pytest.mark.parametrize("runs", [1, 3, 7])
def test_two_workers_give_the_one_process_picture(files, client, scene, runs):
    report = Report()
    got = render_distributed(files[0], scene, client, labels=files[1], memory_limit=TINY,
                             runs=runs, report=report)  # fmt: skip
    assert report.brick == 32 and report.visible > 1 and 1 <= report.runs <= runs
    _same(_one_process(files, scene), got)


def test_rays_that_cross_runs_partly_opaque_are_cast_again(files, client):
    """Skin in front of bone: rays leave a run partly opaque, and the runs behind are cast
    again from the alpha they arrive with."""
    scene = SCENES[1].replace(vicinity=VicinityParams())
    report = Report()
    got = render_distributed(files[0], scene, client, labels=files[1], memory_limit=TINY,
                             runs=8, report=report)  # fmt: skip
    assert report.runs >= 4 and report.recast >= 2
    _same(_one_process(files, scene), got)


def _across_runs(files, client, raycast_params):
    """The skin-and-bone scene with ``raycast_params`` in 8 runs on the workers, rays cast
    again among them: checked against one process, whose buffers it returns."""
    scene = SCENES[1].replace(vicinity=VicinityParams(), raycast_params=raycast_params)
    report = Report()
    got = render_distributed(files[0], scene, client, labels=files[1], memory_limit=TINY,
                             runs=8, report=report)  # fmt: skip
    assert report.runs >= 4 and report.recast >= 2
    want = _one_process(files, scene)
    _same(want, got)
    return want


def test_a_refined_depth_across_runs_is_the_one_process_depth(files, client):
    """Depth refinement on the workers: its fine samples after each brick, from the opacity
    the rays arrive with where a run is cast again."""
    want = _across_runs(files, client, RaycastParams(sample_distance=1.5, refine_depth=True))
    plain = _one_process(
        files,
        SCENES[1].replace(
            vicinity=VicinityParams(), raycast_params=RaycastParams(sample_distance=1.5)
        ),
    )
    assert (plain.depth != want.depth).mean() > 0.02


@pytest.mark.parametrize("step", [0.75, 2.0])
def test_pre_integrated_segments_across_runs_are_the_one_process_segments(files, client, step):
    """Pre-integrated and lit at the voxels on the workers: a run's rays start without the
    sample before, which they take again at the front of their first segment, its Phong terms
    with it; the rays cast again arrive with their alpha."""
    want = _across_runs(files, client, RaycastParams(sample_distance=step, preintegrate=True))
    point = _one_process(
        files,
        SCENES[1].replace(
            vicinity=VicinityParams(), raycast_params=RaycastParams(sample_distance=step)
        ),
    )
    assert np.abs(point.color - want.color).max() > 0.01  # segments, not samples


def test_each_run_stays_on_its_worker_and_its_bricks_in_its_cache(files, client):
    """The same frame again: every run on the worker that cast it, whose cache (a budget of
    16 MB: bricks of 32, the frame's in a worker's cache, with their voxels' normal codes)
    holds its bricks, so that no brick is read a second time."""
    limit = 16_000_000
    scene, first, again = SCENES[0], Report(), Report()
    for report in (first, again):
        got = render_distributed(files[0], scene, client, labels=files[1], memory_limit=limit,
                                 runs=6, report=report)  # fmt: skip
    assert first.brick == 32 and first.runs >= 4 and first.read >= first.runs and again.read == 0
    _same(_one_process(files, scene), got)


def test_the_client_reads_no_voxel(files, client, monkeypatch):
    """The value ranges and the bricks are read on the workers: here both would raise."""
    import vomkit.bricks
    import vomkit.raycaster.streamed

    def refuse(*a, **k):
        raise AssertionError("the client read voxels")

    monkeypatch.setattr(vomkit.bricks, "scan_ranges", refuse)
    monkeypatch.setattr(vomkit.raycaster.streamed, "read_brick", refuse)
    scene = SCENES[0]
    got = render_distributed(files[0], scene, client, labels=files[1], memory_limit=TINY, runs=4)
    _same(_one_process(files, scene), got)


def test_a_lost_worker_changes_nothing(files, client):
    """A worker killed while its runs are cast: Dask casts them again elsewhere from the same
    inputs, and the picture is the same."""
    scene = vomkit.Scene(size=(160, 128), camera=Camera(azimuth=-40, elevation=20),
                         transfer_function="ct-skin-bone")  # fmt: skip
    pids = client.run(os.getpid)
    result, errors = {}, []

    def go():
        try:
            result["frame"] = render_distributed(files[0], scene, client, labels=files[1],
                                                 memory_limit=TINY, runs=12)  # fmt: skip
        except Exception as e:  # noqa: BLE001 - reported by the assertion below
            errors.append(e)

    thread = threading.Thread(target=go)
    thread.start()
    deadline = time.monotonic() + 120
    victim = None
    while victim is None and time.monotonic() < deadline and thread.is_alive():
        busy = [w for w, tasks in client.processing().items() if tasks]
        if busy:
            victim = busy[0]
        time.sleep(0.02)
    assert victim is not None, "no task was seen running"
    os.kill(pids[victim], signal.SIGKILL)
    thread.join(300)
    assert not thread.is_alive() and not errors, errors
    _same(_one_process(files, scene), result["frame"])
    client.wait_for_workers(2, timeout=120)  # the nanny started a new one


def _part(rect, alpha, hit, new, depth, rgb):
    shape = (rect[1] - rect[0], rect[3] - rect[2])
    full = np.full
    return Part(rect, full((*shape, 3), rgb), full(shape, alpha), full(shape, hit),
                full(shape, new), full(shape, depth, np.float32),
                full(shape, 7 if new else 0, np.int32),
                full((*shape, 3), 1.0, np.float32))  # fmt: skip


def test_over_is_associative_and_takes_the_first_hit():
    a = _part((0, 4, 0, 4), 0.3, False, False, 1.0, 0.1)
    b = _part((2, 6, 1, 5), 0.96, True, True, 0.4, 0.2)
    c = _part((1, 5, 0, 3), 0.99, True, True, 0.7, 0.05)
    left, right = over(over(a, b), c), over(a, over(b, c))
    for name in ("alpha", "hit", "new", "depth", "ids", "normal"):
        assert np.array_equal(getattr(left, name), getattr(right, name)), name
    np.testing.assert_allclose(left.rgb, right.rgb, rtol=0, atol=1e-15)  # sums, in any order
    assert left.rect == (0, 6, 0, 5)
    # where b and c overlap, b (in front) reached the threshold: its depth, no c normals
    assert left.depth[3, 2] == np.float32(0.4) and left.ids[3, 2] == 7
    assert left.normal[3, 2, 0] == 2.0  # a's and b's sums, not c's
    assert np.isclose(left.rgb[3, 2, 0], 0.35)
