"""python/examples/ray_batch.py on a real local Ray instance (2 CPUs) over
four synthetic clips: every result equals the serial run."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import mvtap
from conftest import load_scene

ray = pytest.importorskip("ray")

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "ray_batch.py"


def make_clip(mvtap_cli, root, seed):
    """A clip folder as the example reads it: frames/, queries.csv, cameras.json."""
    clip = root / f"clip{seed}"
    clip.mkdir(parents=True)
    mvtap_cli("synth", "--seed", seed, "--views", "2", "--frames", "8", "--size", "48x64",
              "--points", "6", "--supersample", "1", "--output", clip / "scene.npz",
              "--frames-dir", clip / "frames")
    s = load_scene(clip / "scene.npz")
    (clip / "scene.npz").unlink()
    views = sorted(p.name for p in (clip / "frames").iterdir())
    rows = ["point,view,t,x,y"]
    for v, name in enumerate(views):
        for p, (t, x, y) in enumerate(s["queries"][v]):
            if t < s["video"].shape[1]:
                rows.append(f"{p},{name},{int(t)},{float(x)!r},{float(y)!r}")
    (clip / "queries.csv").write_text("\n".join(rows) + "\n")
    cams = {"convention": "world_to_camera", "views": {
        name: {"K": s["intrinsics"][v, 0].astype(float).tolist(),
               "matrix": s["extrinsics"][v, 0].astype(float).tolist()}
        for v, name in enumerate(views)}}
    (clip / "cameras.json").write_text(json.dumps(cams))
    return clip


def test_ray_batch_equals_the_serial_run(mvtap_cli, tmp_path):
    sys.path.insert(0, str(EXAMPLE.parent))
    import ray_batch

    clips = [make_clip(mvtap_cli, tmp_path / "clips", seed) for seed in range(4)]
    serial_dir = tmp_path / "serial"
    serial_dir.mkdir()
    tracker = mvtap.Tracker.weight_free()
    serial = {c.name: ray_batch.track_clip(tracker, c, serial_dir) for c in clips}

    # The actors import ray_batch as this process does.
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(EXAMPLE.parent)}})
    try:
        done = ray_batch.run(tmp_path / "clips", tmp_path / "ray", actors=2)
    finally:
        ray.shutdown()
    assert sorted(pathlib.Path(c).name for c in done) == sorted(serial)
    for clip, path in done.items():
        want = np.load(serial[pathlib.Path(clip).name])
        got = np.load(path)
        assert pathlib.Path(path).parent == (tmp_path / "ray").resolve()
        for key in ("tracks", "visibility", "confidence"):
            np.testing.assert_array_equal(got[key], want[key])
