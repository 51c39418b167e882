"""vomkit.batch and the batch / turntable commands: a 2-process LocalCluster renders the
same images as ``vomkit.render``, bad scans are rows, a dying worker loses nothing,
``--resume`` renders only what is missing, movies decode."""

from __future__ import annotations

import csv
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vomkit
from vomkit.batch import (
    Case,
    parse_views,
    read_manifest,
    render_batch,
    render_turntable,
    runner,
    tasks,
)
from vomkit.batch.movie import read_video
from vomkit.batch.report import COLUMNS
from vomkit.cli import main
from vomkit.scene import Scene

distributed = pytest.importorskip("distributed")

SIZE = (48, 48)
SCENE = Scene(size=SIZE)


def as_uint8(image: np.ndarray) -> np.ndarray:
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def results(folder: Path) -> list[dict]:
    return list(csv.DictReader(io.StringIO((folder / "results.csv").read_text())))


def png(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


@pytest.fixture(scope="module")
def scans(tmp_path_factory) -> Path:
    """Phantom variants: two .npy, one NIfTI, a label map, a corrupt file."""
    import nibabel as nib

    folder = tmp_path_factory.mktemp("scans")
    v = vomkit.sample(64)
    np.save(folder / "a.npy", v.data)
    np.save(folder / "b.npy", np.ascontiguousarray(v.data[:, ::-1]))
    np.save(folder / "a_labels.npy", v.labels)
    img = nib.Nifti1Image(np.ascontiguousarray(v.data.transpose(2, 1, 0)), np.diag([2, 2, 2, 1]))
    nib.save(img, folder / "c.nii.gz")
    (folder / "corrupt.npy").write_bytes(b"\x93NUMPY not really")
    return folder


@pytest.fixture(scope="module")
def client():
    """Two worker processes, one thread each, on 127.0.0.1; closed after the module."""
    from vomkit.batch import local_cluster

    with local_cluster(2) as cluster, distributed.Client(cluster) as c:
        yield c


@pytest.mark.cluster
def test_local_workers_run_one_thread_each_with_glibcs_own_malloc(client):
    def environ():
        import os

        return {k: os.environ.get(k) for k in ("NUMBA_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_")}

    found = client.run(environ)
    assert len(found) == 2
    # Dask's default MALLOC_TRIM_THRESHOLD_ makes every scan-sized array a fresh mapping
    assert all(
        e == {"NUMBA_NUM_THREADS": "1", "MALLOC_TRIM_THRESHOLD_": None} for e in found.values()
    )


def reference(scan: Path, scene: Scene, labels: Path | None = None, structures=None):
    """What ``vomkit.render`` makes of the scan in this process."""
    volume = vomkit.load(scan, labels=labels) if labels else vomkit.load(scan)
    scene = tasks.case_scene(scene, volume, structures)
    return as_uint8(vomkit.render(volume, scene, backend="cpu").image)


def write_manifest(path: Path, rows: list[str]) -> Path:
    path.write_text("scan,labels,structures,out\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.cluster
def test_batch_on_two_workers_matches_render(client, scans, tmp_path):
    url = (scans / "c.nii.gz").as_uri()  # a URL reaches the workers as it is, read by fsspec
    manifest = write_manifest(
        scans / "ok.csv",
        ["a.npy,,,", "b.npy,,,bee", "c.nii.gz,,,", "a.npy,a_labels.npy,5,halo", f"{url},,,curl"],
    )
    cases = read_manifest(manifest)
    views = parse_views("front,90")
    result = render_batch(cases, SCENE, tmp_path, client=client, views=views)
    assert result.failed == 0 and result.rendered == 5
    assert set(result.warm_up_s) == set(client.scheduler_info()["workers"])
    assert all(s >= 0 for s in result.warm_up_s.values())
    rows = results(tmp_path)
    assert tuple(rows[0]) == COLUMNS
    assert [r["case"] for r in rows] == ["a", "bee", "c", "halo", "curl"]
    for row, case in zip(rows, cases, strict=True):
        assert row["status"] == "ok", row["message"]
        outputs = row["outputs"].split(";")
        assert outputs == [f"{case.name}-front.png", f"{case.name}-az90.png"]
        for name, view in zip(outputs, views, strict=True):
            scan = Path(case.scan) if "://" not in case.scan else scans / "c.nii.gz"
            want = reference(scan, view.apply(SCENE), case.labels and Path(case.labels),
                             case.structures)  # fmt: skip
            np.testing.assert_array_equal(png(tmp_path / name), want)  # byte for byte
    halo, plain = png(tmp_path / "halo-front.png"), png(tmp_path / "a-front.png")
    assert (halo != plain).any()  # the structure's halo changed the image
    page = (tmp_path / "index.html").read_text()
    assert 'src="bee-az90.png"' in page and str(tmp_path) not in page
    assert not list(tmp_path.glob(".*part*"))


@pytest.mark.cluster
def test_bad_scans_are_error_rows_and_exit_1(client, scans, tmp_path, monkeypatch):
    manifest = write_manifest(
        tmp_path / "m.csv",
        [f"{scans / 'a.npy'},,,", f"{scans / 'corrupt.npy'},,,", "missing.npy,,,", ],
    )  # fmt: skip
    out = tmp_path / "out"
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", client.scheduler.address)
    assert main(["batch", str(manifest), "-o", str(out), "--size", "48x48", "-q"]) == 1
    rows = {r["case"]: r for r in results(out)}
    assert rows["a"]["status"] == "ok" and (out / "a.png").is_file()
    for case, words in (("corrupt", "corrupt.npy"), ("missing", "missing.npy")):
        assert rows[case]["status"] == "error"
        assert words in rows[case]["message"] and "\n" not in rows[case]["message"]
        assert rows[case]["outputs"] == ""
    assert 'class="case error"' in (out / "index.html").read_text()


@pytest.mark.cluster
def test_a_worker_dying_in_its_first_task_loses_nothing(client, scans, tmp_path):
    marker = tmp_path / "died"

    def die_once(marker: str):  # runs in each worker process; one of them dies, once
        import os

        from vomkit.batch import tasks

        original = tasks.output_names

        def dying(*args, **kwargs):
            try:
                fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                return original(*args, **kwargs)
            os.close(fd)
            os._exit(1)

        tasks.output_names = dying

    client.run(die_once, str(marker))
    cases = [Case(name=f"k{i}", scan=str(scans / "a.npy")) for i in range(4)]
    out = tmp_path / "out"
    result = render_batch(cases, SCENE, out, client=client, views=parse_views("front,left"))
    assert marker.exists()  # a worker did die
    assert result.failed == 0, [r["message"] for r in result.rows.values()]
    want = reference(scans / "a.npy", SCENE.replace(camera=vomkit.Camera()))
    names = sorted(p.name for p in out.iterdir())
    expected = sorted(f"k{i}-{v}.png" for i in range(4) for v in ("front", "left"))
    assert names == sorted([*expected, "index.html", "results.csv"])  # once each, no .part
    for i in range(4):
        np.testing.assert_array_equal(png(out / f"k{i}-front.png"), want)
    client.wait_for_workers(2, timeout=60)


def test_resume_renders_only_what_is_missing(scans, tmp_path, monkeypatch):
    cases = [Case(name=n, scan=str(scans / "a.npy")) for n in ("p", "q", "r")]
    calls, interrupt = [], ["q"]
    real = runner.run_case

    def interrupted(job):
        calls.append(job.case)
        if job.case in interrupt:
            interrupt.clear()
            raise RuntimeError("interrupted")  # as a Ctrl-C or a lost client would
        return real(job)

    monkeypatch.setattr(runner, "run_case", interrupted)
    with pytest.raises(RuntimeError, match="interrupted"):
        render_batch(cases, SCENE, tmp_path)  # in this process
    done = {r["case"]: r for r in results(tmp_path)}
    assert list(done) == ["p"] and done["p"]["status"] == "ok"  # kept what it had finished

    calls.clear()
    result = render_batch(cases, SCENE, tmp_path, resume=True)
    assert calls == ["q", "r"] and result.skipped == 1 and result.rendered == 2
    (tmp_path / "r.png").unlink()
    calls.clear()
    render_batch(cases, SCENE, tmp_path, resume=True)
    assert calls == ["r"]  # its output was gone
    calls.clear()
    render_batch(cases, SCENE.replace(shift=50.0), tmp_path, resume=True)
    assert calls == ["p", "q", "r"]  # another scene: everything again
    calls.clear()
    os.utime(scans / "b.npy")
    render_batch([*cases, Case(name="s", scan=str(scans / "b.npy"))], SCENE.replace(shift=50.0),
                 tmp_path, resume=True)  # fmt: skip
    assert calls == ["s"]
    rows = results(tmp_path)
    assert [r["case"] for r in rows] == ["p", "q", "r", "s"]
    assert all(r["status"] == "ok" for r in rows)


@pytest.mark.cluster
def test_turntable_on_two_workers(client, scans, tmp_path):
    scan = tmp_path / "spin.npy"
    np.save(scan, np.load(scans / "a.npy"))
    before = dict(client.run(tasks.worker_stats))
    frames = tmp_path / "frames"
    result = render_turntable(
        str(scan), SCENE, str(frames) + "/", frames=24, elevation=20.0, client=client
    )
    assert result.frames == 24 and set(result.warm_up_s) == set(before)
    after = client.run(tasks.worker_stats)
    for worker, stats in after.items():  # each worker read the volume once for all its frames
        assert stats["loads"] - before[worker]["loads"] <= 1
    assert sum(s["renders"] - before[w]["renders"] for w, s in after.items()) == 24
    names = sorted(p.name for p in frames.iterdir())
    assert names == [f"frame-{i:05d}.png" for i in range(24)]
    for i in (0, 5, 23):
        cam = vomkit.Camera(azimuth=15.0 * i, elevation=20.0)
        np.testing.assert_array_equal(
            png(frames / names[i]), reference(scan, SCENE.replace(camera=cam))
        )

    mp4 = tmp_path / "spin.mp4"
    render_turntable(str(scan), SCENE, mp4, frames=24, client=client)
    assert read_video(mp4) == (24, SIZE)  # decoded with PyAV, which wrote it
    gif = tmp_path / "spin.gif"
    assert main(["turntable", str(scan), "-o", str(gif), "--frames", "24", "--size", "48x48",
                 "--scheduler", client.scheduler.address, "-q"]) == 0  # fmt: skip
    with Image.open(gif) as im:
        assert im.n_frames == 24 and im.size == SIZE


@pytest.mark.parametrize(("frames", "workers"), [(120, 1), (120, 2), (24, 2), (360, 16), (3, 8)])
def test_turntable_chunks_shrink_to_single_frames(frames, workers):
    from vomkit.batch.turntable import frame_chunks

    chunks = frame_chunks(frames, workers)
    assert [i for c in chunks for i in c] == list(range(frames))  # every frame once, in order
    sizes = [len(c) for c in chunks]
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] == 1
    # workers end within about a frame of each other; the task count stays logarithmic
    assert sizes[0] == -(-frames // (2 * workers))
    assert len(chunks) <= 2 * workers * (np.log(frames) + 1) + 1


def test_turntable_in_process_keeps_a_halo_and_writes_webm(tmp_path, one_phantom):
    out = tmp_path / "spin.webm"
    argv = ["turntable", "--sample", "phantom", "--structures", "vessels", "--frames", "4",
            "--size", "48x48", "--workers", "0", "-o", str(out), "-q"]  # fmt: skip
    assert main(argv) == 0
    assert read_video(out) == (4, SIZE)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize(
    ("header", "words"),
    [("scan,colour\n", "unknown column 'colour'"), ("labels\n", "no 'scan' column")],
)
def test_cli_bad_manifest_is_one_line(tmp_path, capsys, header, words):
    manifest = tmp_path / "m.csv"
    manifest.write_text(header + "a.npy,x\n")
    assert main(["batch", str(manifest), "-o", str(tmp_path / "out"), "--workers", "0"]) == 1
    line = one_error_line(capsys)
    assert line.startswith("vomkit batch: error: ") and words in line and "m.csv" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["batch", "{tmp}/nothing.csv", "-o", "{tmp}/o"], "no such manifest"),
        (["batch", "{tmp}/*.nii.gz", "-o", "{tmp}/o"], "no scan matches"),
        (["batch", "{tmp}/*.npy", "-o", "{tmp}/o"], "no scan matches"),
        (["turntable", "--sample", "-o", "{tmp}/spin.avi"], "expected .mp4"),
        (["turntable", "--sample", "-o", "{tmp}/spin.mp4", "--size", "47x48"], "even width"),
        (["turntable", "--sample", "-o", "{tmp}/nope/spin.gif"], "does not exist"),
        (["turntable", "vomkit:liver", "-o", "{tmp}/spin.gif"], "unknown sample"),
        (["turntable", "{tmp}/gone.nii.gz", "-o", "{tmp}/spin.gif"], "gone.nii.gz"),
    ],
)
def test_cli_errors_are_one_line(tmp_path, capsys, argv, words):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv] + ["--workers", "0"]
    assert main(argv) == 1
    assert words in one_error_line(capsys)


def test_cli_names_the_extra_when_dask_is_missing(tmp_path, capsys, monkeypatch, scans):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    argv = ["batch", str(scans / "a.npy"), "-o", str(tmp_path / "o"), "--workers", "2"]
    assert main(argv) == 1
    assert 'pip install "vomkit[batch]"' in one_error_line(capsys)


def test_bad_views_name_the_option():
    for text in ("front,sideways", "10:95", "front,front"):
        with pytest.raises(vomkit.errors.ParameterError, match="view"):
            parse_views(text)
    assert [v.name for v in parse_views("top,30,120:20,-45")] == [
        "top", "az30", "az120-el20", "azm45",
    ]  # fmt: skip


def test_vomkit_imports_without_dask_and_batch_stays_on_top():
    code = (
        "import sys, vomkit, vomkit.batch, vomkit.batch.runner, vomkit.batch.turntable;"
        "assert 'distributed' not in sys.modules and 'dask' not in sys.modules;"
        "assert not [m for m in sys.modules if m.startswith(('vomkit.cli', 'vomkit.viewer'))]"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(vomkit.__file__).parents[1])}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=60)


def test_real_scans_through_the_cli(shared_data, tmp_path):
    """ct-head from a glob and cta-aorta with its labels from a manifest, in this process."""
    head = shared_data / "ct-head" / "CThead.nhdr"
    out = tmp_path / "head"
    argv = ["batch", str(shared_data / "ct-head" / "*.nhdr"), "-o", str(out), "--preset",
            "ct-bone", "--shift", "1024", "--size", "48x48", "--views", "left", "--workers", "0",
            "-q"]  # fmt: skip
    assert main(argv) == 0
    scene = Scene(transfer_function="ct-bone", shift=1024.0, size=SIZE)
    want = reference(head, parse_views("left")[0].apply(scene))
    np.testing.assert_array_equal(png(out / "CThead-left.png"), want)

    aorta = shared_data / "cta-aorta"
    manifest = tmp_path / "m.csv"
    manifest.write_text(
        f"scan,labels,structures\n{aorta / 'ct.nii.gz'},{aorta / 'labels' / 'aorta.nii.gz'},aorta\n"
    )
    out = tmp_path / "aorta"
    argv = ["batch", str(manifest), "-o", str(out), "--preset", "ct-vessels", "--size", "48x48",
            "--workers", "0", "-q"]  # fmt: skip
    assert main(argv) == 0
    (row,) = results(out)
    assert row["status"] == "ok" and row["outputs"] == "ct.png"
    want = reference(aorta / "ct.nii.gz", Scene(transfer_function="ct-vessels", size=SIZE),
                     aorta / "labels" / "aorta.nii.gz", "aorta")  # fmt: skip
    np.testing.assert_array_equal(png(out / "ct.png"), want)


def test_figure_per_view_is_the_papers_triptych(scans, tmp_path):
    from vomkit.figure import compose_figure, figure_panels

    case = Case(name="f", scan=str(scans / "a.npy"))
    result = render_batch([case], SCENE, tmp_path, views=parse_views("top"), figure=True)
    assert result.rows["f"]["outputs"] == "f-top.png;f-top-figure.png"
    scene = parse_views("top")[0].apply(SCENE)
    frame = vomkit.render(vomkit.load(scans / "a.npy"), scene, backend="cpu")
    np.testing.assert_array_equal(
        png(tmp_path / "f-top-figure.png"), compose_figure(figure_panels(frame))
    )


# --- cases that stall, workers killed mid-write, outputs cut short -----------------------------


@pytest.fixture
def stalling(tmp_path):
    """A scan whose read never ends (a named pipe nobody writes); unblocked at the end."""
    path = tmp_path / "stall.npy"
    os.mkfifo(path)
    yield path
    try:  # a reader still blocked on it gets an empty file and fails
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
    except OSError:
        pass


def _cli_batch(argv: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    """``vomkit batch`` in a subprocess, bounded: a run that stalls fails the test."""
    code = "import sys; from vomkit.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, "batch", *argv],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


@pytest.mark.slow
def test_a_case_past_its_timeout_is_an_error_row_in_this_process(scans, stalling, tmp_path):
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"scan,out\n{scans / 'a.npy'},a\n{stalling},stall\n{scans / 'b.npy'},b\n")
    out = tmp_path / "out"
    run = _cli_batch([str(manifest), "-o", str(out), "--size", "32x32", "--workers", "0",
                      "--case-timeout", "5", "-q"])  # fmt: skip
    assert run.returncode == 1, run.stderr
    rows = {r["case"]: r for r in results(out)}
    assert rows["stall"]["status"] == "error"
    assert rows["stall"]["message"] == "stopped after 5 s (--case-timeout)"
    assert rows["a"]["status"] == rows["b"]["status"] == "ok"  # the batch went on
    assert sorted(p.name for p in out.iterdir()) == ["a.png", "b.png", "index.html", "results.csv"]


@pytest.mark.slow
def test_a_case_scene_with_a_tiny_sample_distance_is_an_error_row(scans, tmp_path):
    (tmp_path / "fine.json").write_text('{"raycast_params": {"sample_distance": 1e-9}}')
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"scan,scene,out\n{scans / 'a.npy'},fine.json,fine\n{scans / 'b.npy'},,b\n")
    out = tmp_path / "out"
    run = _cli_batch([str(manifest), "-o", str(out), "--size", "32x32", "--workers", "0", "-q"])
    assert run.returncode == 1, run.stderr
    rows = {r["case"]: r for r in results(out)}
    assert rows["fine"]["status"] == "error" and "sample distance 1e-09" in rows["fine"]["message"]
    assert rows["b"]["status"] == "ok"


@pytest.mark.parametrize("resume", [False, True])
def test_files_a_killed_writer_left_are_removed_on_the_next_run(scans, tmp_path, resume):
    case = Case(name="a", scan=str(scans / "a.npy"))
    render_batch([case], SCENE, tmp_path)
    left = [".a.png.k1ll3d0x.part.png", ".results.csv.4bcd3fgh.part.csv"]
    kept = [".other.png.k1ll3d0x.part.png", ".a.png.notes", "mine.part.png"]  # not this batch's
    for name in left + kept:
        (tmp_path / name).write_bytes(b"\x89PNG\r\n\x1a\n half")
    render_batch([case], SCENE, tmp_path, resume=resume)
    names = {p.name for p in tmp_path.iterdir()}
    assert not names & set(left)
    assert set(kept) <= names


@pytest.mark.parametrize("cut", ["half", "empty", "not a png"])
def test_resume_renders_again_an_output_cut_short(scans, tmp_path, cut):
    cases = [Case(name=n, scan=str(scans / "a.npy")) for n in ("p", "q")]
    render_batch(cases, SCENE, tmp_path)
    whole = (tmp_path / "p.png").read_bytes()
    broken = {"half": whole[: len(whole) // 2], "empty": b"", "not a png": b"x" * len(whole)}
    (tmp_path / "p.png").write_bytes(broken[cut])
    result = render_batch(cases, SCENE, tmp_path, resume=True)
    assert result.rendered == 1 and result.skipped == 1
    assert (tmp_path / "p.png").read_bytes() == whole


def test_case_timeout_must_be_positive_seconds(scans, tmp_path):
    for bad in (0, -1.0, float("nan"), float("inf"), "5"):
        with pytest.raises(vomkit.errors.ParameterError, match="case-timeout"):
            render_batch([], SCENE, tmp_path, case_timeout=bad)


@pytest.mark.slow
@pytest.mark.cluster
def test_a_case_past_its_timeout_is_stopped_and_its_worker_restarted(
    client, scans, stalling, tmp_path
):
    """Last in this module: it restarts one of the module's two workers."""
    import threading

    cases = [
        Case(name="a", scan=str(scans / "a.npy")),
        Case(name="stall", scan=str(stalling)),
        Case(name="b", scan=str(scans / "b.npy")),
        Case(name="c", scan=str(scans / "c.nii.gz")),
    ]
    done: dict = {}
    batch = threading.Thread(
        target=lambda: done.update(
            result=render_batch(cases, SCENE, tmp_path, client=client, case_timeout=5)
        )
    )
    batch.start()
    batch.join(timeout=240)
    assert not batch.is_alive(), "the batch did not finish"
    rows = done["result"].rows
    assert rows["stall"]["status"] == "error"
    assert rows["stall"]["message"] == "stopped after 5 s (--case-timeout)"  # and restarted
    assert all(rows[c]["status"] == "ok" for c in ("a", "b", "c")), rows
    client.wait_for_workers(2, timeout=60)
    assert not any(r.get("message") for r in results(tmp_path) if r["case"] != "stall")
