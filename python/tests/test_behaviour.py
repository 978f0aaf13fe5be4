"""What a Python user expects: every bad argument an mvtap.Error, the GIL
released while tracking, Ctrl-C and callables cancelling, one Tracker
shared by threads."""

import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import mvtap
from conftest import load_scene, tiny_case


@pytest.fixture(scope="module")
def tiny():
    case, _, scene, _ = tiny_case()
    return mvtap.Tracker(case / "weights.safetensors"), scene


def cams(scene):
    return dict(intrinsics=scene["intrinsics"], extrinsics=scene["extrinsics"])


def _bad_calls(scene):
    v = scene["video"]
    q = scene["queries"]
    k, e = scene["intrinsics"], scene["extrinsics"]
    return [
        ("video has shape", dict(video=v[..., :2], queries=q)),
        ("video has shape", dict(video=v[0, 0], queries=q)),
        ("video has dtype", dict(video=v.astype(np.float32), queries=q)),
        ("expected uint8 RGB in [0, 255]", dict(video=v.astype(np.int16) + 300, queries=q)),
        ("video has shape ()", dict(video=object(), queries=q)),
        ("video has dtype object", dict(video=np.empty(v.shape, object), queries=q)),
        ("queries has shape", dict(video=v, queries=q[..., :2])),
        ("queries has shape", dict(video=v, queries=q[0])),
        ("queries has dtype", dict(video=v, queries=np.full(q.shape, "a"))),
        ("no queries", dict(video=v)),
        ("not both", dict(video=v, queries=q, grid_size=2)),
        ("grid_size must be a non-negative integer", dict(video=v, grid_size=-1)),
        ("grid_size must be an integer", dict(video=v, grid_size=1.5)),
        ("together", dict(video=v, queries=q, intrinsics=k)),
        ("intrinsics has shape", dict(video=v, queries=q, intrinsics=k[:, :, :2], extrinsics=e)),
        ("extrinsics has shape", dict(video=v, queries=q, intrinsics=k, extrinsics=e[:1])),
        ("iters must be at least 1", dict(video=v, queries=q, iters=0)),
        ("iters must be an integer", dict(video=v, queries=q, iters="4")),
        ("resolution", dict(video=v, queries=q, resolution="huge")),
        ("resolution", dict(video=v, queries=q, resolution="0x8")),
        ("resolution must be a str", dict(video=v, queries=q, resolution=(96, 128))),
        ("precision", dict(video=v, queries=q, precision="half")),
        ("support_grid must be at most 64", dict(video=v, queries=q, support_grid=65)),
        ("backward must be a bool", dict(video=v, queries=q, backward="yes")),
        ("progress must be None, False or a callable", dict(video=v, queries=q, progress=3)),
        ("progress must be None, False or a callable", dict(video=v, queries=q, progress=True)),
        # Values the library checks: a query outside the frame.
        ("input:", dict(video=v, queries=np.where(q == q, 1e6, q).astype(np.float32))),
        ("input:", dict(video=v, queries=np.full_like(q, np.nan))),
    ]


def test_every_bad_argument_is_an_mvtap_error(tiny):
    tracker, scene = tiny
    for says, kwargs in _bad_calls(scene):
        if "intrinsics" not in kwargs and "extrinsics" not in kwargs and "together" != says:
            kwargs.update(intrinsics=scene["intrinsics"], extrinsics=scene["extrinsics"])
        kwargs.setdefault("progress", False)
        kwargs.setdefault("resolution", "native")
        with pytest.raises(mvtap.Error) as info:
            tracker.track(**kwargs)
        assert isinstance(info.value, ValueError), (says, info.value)
        assert says in str(info.value), (says, str(info.value))


def test_bad_weights_and_files_are_mvtap_errors(tmp_path):
    with pytest.raises(mvtap.FileError) as info:
        mvtap.Tracker(tmp_path / "missing.safetensors")
    assert "missing.safetensors" in str(info.value)
    assert isinstance(info.value, OSError)
    (tmp_path / "junk.safetensors").write_bytes(b"definitely not weights")
    with pytest.raises(mvtap.FormatError):
        mvtap.Tracker(tmp_path / "junk.safetensors")
    with pytest.raises(mvtap.Error):
        mvtap.Tracker(b"")
    with pytest.raises(mvtap.FormatError):
        mvtap.Tracker(b"\x00" * 64)
    with pytest.raises(mvtap.InputError):
        mvtap.Tracker(42)
    with pytest.raises(mvtap.InputError):
        mvtap.Tracker("")
    with pytest.raises(mvtap.FileError):
        mvtap.load_video(tmp_path / "no_such_folder")
    with pytest.raises(mvtap.InputError):
        mvtap.load_video(3)
    with pytest.raises(mvtap.InputError):
        mvtap.load_video(tmp_path, views="cam0")
    video = np.zeros((1, 2, 8, 8, 3), np.uint8)
    with pytest.raises(mvtap.FileError):
        mvtap.load_queries(tmp_path / "q.csv", video)
    (tmp_path / "q.csv").write_text("view,t,x,y\n0,5,1,1\n")
    with pytest.raises(mvtap.InputError) as info:
        mvtap.load_queries(tmp_path / "q.csv", video)
    assert "q.csv:2" in str(info.value)
    with pytest.raises(mvtap.InputError):
        mvtap.load_cameras(tmp_path / "q.csv", video)


def test_the_gil_is_released_while_tracking(synth_scene):
    s = load_scene(synth_scene)
    # A longer clip for the weight-free tracker (it reports only its start
    # and end, so the whole run lies between two callbacks).
    video = np.concatenate([s["video"]] * 4, axis=1)
    tracker = mvtap.Tracker.weight_free()
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    marks = {}

    def progress(done, total):
        marks[done] = len(ticks)

    thread = threading.Thread(target=count)
    thread.start()
    try:
        start = time.perf_counter()
        tracker.track(video, s["queries"], progress=progress)
        elapsed = time.perf_counter() - start
    finally:
        stop.set()
        thread.join()
    assert set(marks) == {0, 1}
    ran = marks[1] - marks[0]
    # The counter ticks about once a millisecond when it can run at all.
    assert ran >= max(5, int(elapsed * 1000 * 0.1)), (ran, elapsed)


def test_ctrl_c_cancels_within_a_window(tiny):
    tracker, scene = tiny
    seen = []
    fired = threading.Event()

    def progress(done, total):
        seen.append((done, total))
        if done == 1 and not fired.is_set():
            fired.set()
            # As a terminal's Ctrl-C: SIGINT to the process, from another thread.
            threading.Thread(target=signal.raise_signal, args=(signal.SIGINT,)).start()
            time.sleep(0.05)

    with pytest.raises(KeyboardInterrupt):
        tracker.track(scene["video"], scene["queries"], resolution="native", progress=progress,
                      **cams(scene))
    total = seen[0][1]
    # Stopped at the next event or the one after (the signal lands while
    # the run goes on), long before the end.
    assert seen[-1][0] <= 3 < total, seen


def test_callables_cancel(tiny):
    tracker, scene = tiny
    events = []

    def stop_at_two(done, total):
        events.append(done)
        return done >= 2

    with pytest.raises(mvtap.CancelledError):
        tracker.track(scene["video"], scene["queries"], resolution="native", progress=stop_at_two,
                      **cams(scene))
    assert events[-1] == 2

    class Boom(RuntimeError):
        pass

    def boom(done, total):
        if done == 1:
            raise Boom("from the callback")

    with pytest.raises(Boom):
        tracker.track(scene["video"], scene["queries"], resolution="native", progress=boom,
                      **cams(scene))
    # The tracker is still usable afterwards, and reports (0..total).
    events.clear()
    tracker.track(scene["video"], scene["queries"], resolution="native",
                  progress=lambda d, t: events.append((d, t)), **cams(scene))
    assert events[0][0] == 0 and events[-1][0] == events[-1][1]
    assert [d for d, _ in events] == sorted(d for d, _ in events)


def test_one_tracker_from_many_threads(tiny, synth_scene):
    tracker, scene = tiny
    s = load_scene(synth_scene)
    jobs = [
        (scene["video"], scene["queries"], scene["intrinsics"], scene["extrinsics"]),
        (scene["video"][:, :8], np.minimum(scene["queries"], [8, 1e9, 1e9]).astype(np.float32),
         scene["intrinsics"][:, :8], scene["extrinsics"][:, :8]),
        (s["video"], s["queries"], s["intrinsics"], s["extrinsics"]),
    ] * 2

    def run(job):
        v, q, k, e = job
        return tracker.track(v, q, intrinsics=k, extrinsics=e, resolution="native", progress=False)

    serial = [run(job) for job in jobs]
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(run, jobs))
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a.tracks, b.tracks)
        np.testing.assert_array_equal(a.visibility, b.visibility)
        np.testing.assert_array_equal(a.confidence, b.confidence)


def test_default_progress_is_silent_without_a_terminal(tiny, capfd):
    tracker, scene = tiny
    tracker.track(scene["video"], scene["queries"], resolution="native", **cams(scene))
    assert "mvtap" not in capfd.readouterr().err
