"""Online streams from Python (Tracker.online): frames pushed one at a time
give, concatenated, what Tracker.track gives on the whole clip, bit for
bit; every bad argument is an mvtap.Error; the GIL is released."""

import threading
import time

import numpy as np
import pytest

import mvtap
from conftest import tiny_case


@pytest.fixture(scope="module")
def tiny():
    case, meta, scene, _ = tiny_case()
    return mvtap.Tracker(case / "weights.safetensors"), meta, scene


def _open(tracker, scene, meta, **kw):
    v, _, h, w, _ = scene["video"].shape
    args = dict(
        height=h, width=w, views=v, queries=scene["queries"], per_frame_cameras=True,
        iters=meta["iters"], resolution="native",
    )
    args.update(kw)
    return tracker.online(**args)


def _push_all(stream, scene, frames=None):
    video = scene["video"] if frames is None else frames
    out = []
    for t in range(video.shape[1]):
        t_cam = t % scene["video"].shape[1]
        out += stream.push(
            video[:, t],
            intrinsics=scene["intrinsics"][:, t_cam],
            extrinsics=scene["extrinsics"][:, t_cam],
        )
    return out + stream.finish()


def _concat(frames):
    return (
        np.stack([f.tracks for f in frames], axis=1),
        np.stack([f.visibility for f in frames], axis=1),
        np.stack([f.confidence for f in frames], axis=1),
    )


def test_online_equals_track_bit_for_bit(tiny):
    tracker, meta, scene = tiny
    offline = tracker.track(
        scene["video"], scene["queries"],
        intrinsics=scene["intrinsics"], extrinsics=scene["extrinsics"],
        iters=meta["iters"], resolution="native", progress=False,
    )
    stream = _open(tracker, scene, meta)
    assert isinstance(stream, mvtap.OnlineStream)
    frames = _push_all(stream, scene)
    v, t, n = meta["shape"]["V"], meta["shape"]["T"], meta["shape"]["N"]
    assert [f.frame for f in frames] == list(range(t))
    f0 = frames[0]
    assert isinstance(f0, mvtap.FinalFrame)
    assert f0.tracks.shape == (v, n, 2) and f0.tracks.dtype == np.float32
    assert f0.visibility.shape == (v, n) and f0.confidence.shape == (v, n)
    tracks, vis, conf = _concat(frames)
    # Bit for bit, not merely close.
    assert tracks.tobytes() == offline.tracks.tobytes()
    assert vis.tobytes() == offline.visibility.tobytes()
    assert conf.tobytes() == offline.confidence.tobytes()
    assert stream.frames_pushed == t and stream.points == n and stream.views == v
    assert "OnlineStream" in repr(stream) and "FinalFrame(frame=0" in repr(f0)


def test_fixed_cameras_and_added_queries(tiny):
    tracker, meta, scene = tiny
    k, e = scene["intrinsics"][:, 0], scene["extrinsics"][:, 0]
    offline = tracker.track(
        scene["video"], scene["queries"], intrinsics=k, extrinsics=e,
        iters=meta["iters"], resolution="native", progress=False,
    )
    q = scene["queries"]
    stream = _open(
        tracker, scene, meta, queries=q[:, :1], per_frame_cameras=False,
        intrinsics=k, extrinsics=e,
    )
    frames = stream.push(scene["video"][:, 0])
    stream.add_queries(q[:, 1:])
    for t in range(1, scene["video"].shape[1]):
        frames += stream.push(scene["video"][:, t])
    frames += stream.finish()
    tracks, vis, _ = _concat(frames)
    assert tracks.tobytes() == offline.tracks.tobytes()
    assert vis.tobytes() == offline.visibility.tobytes()


def test_errors_are_mvtap_errors(tiny):
    tracker, meta, scene = tiny
    video = scene["video"]
    k, e = scene["intrinsics"][:, 0], scene["extrinsics"][:, 0]
    stream = _open(tracker, scene, meta)
    with pytest.raises(mvtap.InputError, match="frames has shape"):
        stream.push(video[:, 0, :-1], intrinsics=k, extrinsics=e)
    with pytest.raises(mvtap.InputError, match="frames has dtype"):
        stream.push(video[:, 0].astype(np.float32), intrinsics=k, extrinsics=e)
    with pytest.raises(mvtap.InputError, match="every frame"):
        stream.push(video[:, 0])
    with pytest.raises(mvtap.InputError, match="together"):
        stream.push(video[:, 0], intrinsics=k)
    with pytest.raises(mvtap.InputError, match="intrinsics has shape"):
        stream.push(video[:, 0], intrinsics=k[:1], extrinsics=e)
    with pytest.raises(mvtap.Error, match="no frames were pushed"):
        stream.finish()
    with pytest.raises(mvtap.InputError, match="queries has shape"):
        stream.add_queries(np.zeros((5,), np.float32))
    # Still usable after refused calls.
    frames = _push_all(stream, scene)
    assert len(frames) == video.shape[1]
    with pytest.raises(mvtap.InputError, match="finished"):
        stream.push(video[:, 0], intrinsics=k, extrinsics=e)
    with pytest.raises(mvtap.InputError, match="finished"):
        stream.finish()
    # Opening.
    with pytest.raises(mvtap.InputError, match="needs cameras"):
        _open(tracker, scene, meta, per_frame_cameras=False)
    with pytest.raises(mvtap.InputError, match="iters"):
        _open(tracker, scene, meta, iters=0)
    with pytest.raises(mvtap.InputError, match="resolution"):
        _open(tracker, scene, meta, resolution="huge")
    with pytest.raises(mvtap.InputError, match="views is 3"):
        _open(tracker, scene, meta, views=3)
    with pytest.raises(mvtap.InputError, match="height must be"):
        _open(tracker, scene, meta, height=-1)
    with pytest.raises(mvtap.InputError, match="empty online setup"):
        _open(tracker, scene, meta, width=0)
    with pytest.raises(mvtap.InputError, match="per_frame_cameras=True"):
        _open(tracker, scene, meta, intrinsics=k, extrinsics=e)
    with pytest.raises(mvtap.InputError, match="lies outside"):
        _open(tracker, scene, meta, queries=scene["queries"] + np.float32(1e6))


def test_late_queries_are_refused(tiny):
    tracker, meta, scene = tiny
    stream = _open(tracker, scene, meta)
    k, e = scene["intrinsics"], scene["extrinsics"]
    for t in range(scene["video"].shape[1]):
        stream.push(scene["video"][:, t], intrinsics=k[:, t], extrinsics=e[:, t])
    with pytest.raises(mvtap.InputError, match="before the first window"):
        stream.add_queries(scene["queries"][:, :1])


def test_weight_free_opens_or_refuses_cleanly(tiny):
    _, meta, scene = tiny
    try:
        stream = _open(mvtap.Tracker.weight_free(), scene, meta)
    except mvtap.InputError as e:
        assert "no online mode" in str(e)
    else:
        frames = _push_all(stream, scene)
        assert [f.frame for f in frames] == list(range(scene["video"].shape[1]))


def test_one_view_takes_hw3_frames(tiny):
    tracker, meta, scene = tiny
    v0 = {
        "video": scene["video"][:1],
        "queries": scene["queries"][:1],
        "intrinsics": scene["intrinsics"][:1],
        "extrinsics": scene["extrinsics"][:1],
    }
    offline = tracker.track(
        v0["video"], v0["queries"], intrinsics=v0["intrinsics"], extrinsics=v0["extrinsics"],
        iters=meta["iters"], resolution="native", progress=False,
    )
    _, _, h, w, _ = v0["video"].shape
    stream = tracker.online(
        height=h, width=w, queries=v0["queries"][0], per_frame_cameras=True,
        iters=meta["iters"], resolution="native",
    )
    frames = []
    for t in range(v0["video"].shape[1]):
        frames += stream.push(
            v0["video"][0, t], intrinsics=v0["intrinsics"][0, t], extrinsics=v0["extrinsics"][0, t]
        )
    frames += stream.finish()
    tracks, _, _ = _concat(frames)
    assert tracks.tobytes() == offline.tracks.tobytes()


def test_the_gil_is_released_during_push_and_finish(tiny):
    tracker, meta, scene = tiny
    # A longer stream: the clip four times over.
    video = np.concatenate([scene["video"]] * 4, axis=1)
    stream = _open(tracker, scene, meta)
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    thread = threading.Thread(target=count)
    thread.start()
    ran, elapsed = 0, 0.0
    try:
        k, e = scene["intrinsics"], scene["extrinsics"]
        t_ = scene["video"].shape[1]
        for t in range(video.shape[1]):
            before, start = len(ticks), time.perf_counter()
            stream.push(video[:, t], intrinsics=k[:, t % t_], extrinsics=e[:, t % t_])
            ran += len(ticks) - before
            elapsed += time.perf_counter() - start
        before, start = len(ticks), time.perf_counter()
        stream.finish()
        ran += len(ticks) - before
        elapsed += time.perf_counter() - start
    finally:
        stop.set()
        thread.join()
    # The counter ticks about once a millisecond when it can run at all.
    assert ran >= max(5, int(elapsed * 1000 * 0.1)), (ran, elapsed)
