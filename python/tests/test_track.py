"""mvtap from Python: the golden fixture, the weight-free tracker, grid and
single-view input, array-likes, and bit-identity with `mvtap track`."""

import pathlib

import numpy as np
import pytest

import mvtap
from conftest import FIXTURES, load_scene, tiny_case

# fixtures/README.md: a correct float32 engine lands within these of the
# float64 reference.
TRACKS_TOL = 2e-3
PROB_TOL = 2e-4


def test_version_and_exports():
    assert isinstance(mvtap.__version__, str) and mvtap.__version__
    assert issubclass(mvtap.InputError, mvtap.Error)
    assert issubclass(mvtap.InputError, ValueError)
    assert issubclass(mvtap.FileError, OSError)
    assert (pathlib.Path(mvtap.__file__).parent / "py.typed").exists()
    assert (pathlib.Path(mvtap.__file__).parent / "__init__.pyi").exists()


# The bare .pth carries no configuration (its model resolution is a
# guess), so it is opened but not held to the fixture.
@pytest.mark.parametrize("weights", ["weights.safetensors", "checkpoint.ckpt"])
def test_golden_tiny_within_tolerance(weights):
    case, meta, scene, expected = tiny_case()
    tracker = mvtap.Tracker(case / weights)
    assert tracker.name == "mvtap"
    out = tracker.track(
        scene["video"], scene["queries"],
        intrinsics=scene["intrinsics"], extrinsics=scene["extrinsics"],
        iters=meta["iters"], resolution="native", progress=False,
    )
    v, t, n = meta["shape"]["V"], meta["shape"]["T"], meta["shape"]["N"]
    assert out.tracks.shape == (v, t, n, 2) and out.tracks.dtype == np.float32
    assert out.visibility.shape == (v, t, n) and out.confidence.shape == (v, t, n)
    assert np.abs(out.tracks - expected["tracks"]).max() <= TRACKS_TOL
    assert np.abs(out.visibility - expected["visibility"]).max() <= PROB_TOL
    assert np.abs(out.confidence - expected["confidence"]).max() <= PROB_TOL
    mask = out.visible()
    assert mask.dtype == np.bool_
    np.testing.assert_array_equal(mask, out.visibility * out.confidence > 0.6)
    np.testing.assert_array_equal(out.visible(0.2), out.visibility * out.confidence > 0.2)


def test_bare_pth_opens():
    case, _, _, _ = tiny_case()
    assert mvtap.Tracker(case / "checkpoint.pth").name == "mvtap"


def cams(scene):
    return dict(intrinsics=scene["intrinsics"], extrinsics=scene["extrinsics"])


def test_weights_from_bytes_match_the_file():
    case, meta, scene, _ = tiny_case()
    args = dict(intrinsics=scene["intrinsics"], extrinsics=scene["extrinsics"],
                resolution="native", progress=False)
    a = mvtap.Tracker(str(case / "weights.safetensors")).track(scene["video"], scene["queries"], **args)
    raw = (case / "weights.safetensors").read_bytes()
    b = mvtap.Tracker(raw).track(scene["video"], scene["queries"], **args)
    np.testing.assert_array_equal(a.tracks, b.tracks)
    np.testing.assert_array_equal(a.visibility, b.visibility)


def test_weight_free_tracks_a_synthetic_scene(synth_scene):
    s = load_scene(synth_scene)
    tracker = mvtap.Tracker.weight_free()
    assert tracker.name == "weight-free"
    out = tracker.track(s["video"], s["queries"], intrinsics=s["intrinsics"],
                        extrinsics=s["extrinsics"], progress=False)
    v, t = s["video"].shape[:2]
    n = s["queries"].shape[1]
    assert out.tracks.shape == (v, t, n, 2)
    assert np.isfinite(out.tracks).all()
    np.testing.assert_array_equal(out.confidence, 1.0)
    # Each query is where it was placed on its query frame.
    for view in range(v):
        for p in range(n):
            f, x, y = s["queries"][view, p]
            if f < t:
                np.testing.assert_allclose(out.tracks[view, int(f), p], [x, y], atol=1e-3)
    # With the ground truth of the generator: most visible points within a few pixels.
    with np.load(synth_scene) as z:
        if "tracks" in z:
            gt = z["tracks"]
            err = np.linalg.norm(out.tracks - gt, axis=-1)
            assert np.median(err) < 3.0


def test_grid_queries():
    case, _, scene, _ = tiny_case()
    out = mvtap.Tracker(case / "weights.safetensors").track(
        scene["video"], grid_size=3, resolution="native", progress=False, **cams(scene))
    v, t = scene["video"].shape[:2]
    assert out.tracks.shape == (v, t, v * 9, 2)
    assert np.isfinite(out.tracks).all()
    # Where the grid is placed is checked against `mvtap track --grid` below
    # (test_identical_to_the_cli_learned).


def test_single_view_is_a_reshape():
    case, _, scene, _ = tiny_case()
    tracker = mvtap.Tracker(case / "weights.safetensors")
    video = scene["video"][0]
    queries = scene["queries"][0]
    k, e = scene["intrinsics"][:1], scene["extrinsics"][:1]
    one = tracker.track(video, queries, intrinsics=k, extrinsics=e, resolution="native", progress=False)
    five = tracker.track(video[None], queries[None], intrinsics=k, extrinsics=e,
                         resolution="native", progress=False)
    assert one.tracks.shape == (1,) + video.shape[:1] + (queries.shape[0], 2)
    np.testing.assert_array_equal(one.tracks, five.tracks)
    np.testing.assert_array_equal(one.visibility, five.visibility)


def test_array_likes_are_converted_once_to_the_same_answer(synth_scene):
    s = load_scene(synth_scene)
    tracker = mvtap.Tracker.weight_free()
    base = tracker.track(s["video"], s["queries"], progress=False)
    # Non-contiguous uint8, int64 video, float64 queries as nested lists.
    strided = np.ascontiguousarray(s["video"][:, :, :, ::-1])[:, :, :, ::-1]
    assert not strided.flags.c_contiguous
    for video, queries in [
        (strided, s["queries"]),
        (s["video"].astype(np.int64), s["queries"].astype(np.float64)),
        (s["video"], s["queries"].tolist()),
    ]:
        out = tracker.track(video, queries, progress=False)
        np.testing.assert_array_equal(out.tracks, base.tracks)


def test_torch_tensors():
    torch = pytest.importorskip("torch")
    case, _, scene, _ = tiny_case()
    tracker = mvtap.Tracker(case / "weights.safetensors")
    a = tracker.track(scene["video"], scene["queries"], resolution="native", progress=False,
                      **cams(scene))
    b = tracker.track(torch.from_numpy(scene["video"]), torch.from_numpy(scene["queries"]),
                      intrinsics=torch.from_numpy(scene["intrinsics"]),
                      extrinsics=torch.from_numpy(scene["extrinsics"]),
                      resolution="native", progress=False)
    np.testing.assert_array_equal(a.tracks, b.tracks)


def _npz(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize(
    "flags,kwargs",
    [
        ([], {}),
        (["--grid", "3"], {"grid_size": 3, "queries": None}),
        (["--support-grid", "2", "--backward", "--iters", "2"],
         {"support_grid": 2, "backward": True, "iters": 2}),
    ],
)
def test_identical_to_the_cli_learned(mvtap_cli, tmp_path, flags, kwargs):
    case, _, scene, _ = tiny_case()
    out_path = tmp_path / "cli.npz"
    mvtap_cli("track", "--quiet", "--weights", case / "weights.safetensors",
              "--input", case / "input.npz", "--resolution", "native",
              "--output", out_path, *flags)
    cli = _npz(out_path)
    args = dict(queries=scene["queries"], intrinsics=scene["intrinsics"],
                extrinsics=scene["extrinsics"], resolution="native", progress=False)
    args.update(kwargs)
    py = mvtap.Tracker(case / "weights.safetensors").track(scene["video"], **args)
    np.testing.assert_array_equal(py.tracks, cli["tracks"])
    np.testing.assert_array_equal(py.visibility, cli["visibility"])
    np.testing.assert_array_equal(py.confidence, cli["confidence"])


def test_identical_to_the_cli_weight_free(mvtap_cli, synth_scene, tmp_path):
    out_path = tmp_path / "cli.npz"
    mvtap_cli("track", "--quiet", "--input", synth_scene, "--output", out_path)
    cli = _npz(out_path)
    s = load_scene(synth_scene)
    py = mvtap.Tracker.weight_free().track(s["video"], s["queries"], intrinsics=s["intrinsics"],
                                           extrinsics=s["extrinsics"], progress=False)
    np.testing.assert_array_equal(py.tracks, cli["tracks"])
    np.testing.assert_array_equal(py.visibility, cli["visibility"])
    np.testing.assert_array_equal(py.confidence, cli["confidence"])


def test_readers_match_the_cli(mvtap_cli, tmp_path):
    """Frames, cameras and queries from files, tracked through Python, equal
    `mvtap track --video --cameras --queries` on the same files."""
    mvtap_cli("synth", "--seed", "3", "--views", "2", "--frames", "6", "--size", "48x64",
              "--points", "4", "--supersample", "1", "--output", tmp_path / "s.npz",
              "--frames-dir", tmp_path / "frames")
    s = load_scene(tmp_path / "s.npz")
    video = mvtap.load_video(tmp_path / "frames")
    np.testing.assert_array_equal(video, s["video"])
    views = sorted(p.name for p in (tmp_path / "frames").iterdir())
    # Queries as CSV, cameras as mvtap JSON, by view name.
    rows = ["view,t,x,y"]
    for v, name in enumerate(views):
        for t, x, y in s["queries"][v]:
            if t < video.shape[1]:
                rows.append(f"{name},{int(t)},{float(x)!r},{float(y)!r}")
    (tmp_path / "q.csv").write_text("\n".join(rows) + "\n")
    cams = {"convention": "world_to_camera", "views": {}}
    for v, name in enumerate(views):
        cams["views"][name] = {
            "K": s["intrinsics"][v, 0].astype(float).tolist(),
            "matrix": s["extrinsics"][v, 0].astype(float).tolist(),
        }
    import json
    (tmp_path / "cams.json").write_text(json.dumps(cams))
    queries = mvtap.load_queries(tmp_path / "q.csv", tmp_path / "frames")
    assert queries.dtype == np.float32 and queries.shape[0] == 2
    k, e = mvtap.load_cameras(tmp_path / "cams.json", tmp_path / "frames")
    assert k.shape == (2, 6, 3, 3) and e.shape == (2, 6, 4, 4)
    # The same from the array: views numbered 0, 1.
    k2, _ = mvtap.load_cameras(tmp_path / "cams.json", [str(tmp_path / "frames" / n) for n in views])
    np.testing.assert_array_equal(k, k2)
    out_path = tmp_path / "cli.npz"
    mvtap_cli("track", "--quiet", "--video", tmp_path / "frames", "--queries", tmp_path / "q.csv",
              "--cameras", tmp_path / "cams.json", "--output", out_path)
    cli = _npz(out_path)
    py = mvtap.Tracker.weight_free().track(video, queries, intrinsics=k, extrinsics=e, progress=False)
    np.testing.assert_array_equal(py.tracks, cli["tracks"])
    np.testing.assert_array_equal(py.visibility, cli["visibility"])
