"""Track many clips with Ray Data: one mvtap.Tracker per actor, one result
file per clip.

A clip is a folder holding ``frames/`` (one subfolder of PNG/JPEG frames per
view, or one video file per view), optionally ``queries.csv`` (else a
``--grid`` of queries) and ``cameras.json`` (COLMAP / OpenCV folders work
too: see mvtap.load_cameras). Each clip's tracks go to
``OUT/<clip>.npz`` (tracks (V, T, N, 2), visibility and confidence (V, T, N)).

    python ray_batch.py CLIPS_DIR OUT_DIR --weights mvtap.safetensors --actors 4
    python ray_batch.py CLIPS_DIR OUT_DIR --grid 8 --address auto   # a running cluster

Each actor loads the weights once and tracks the clips Ray hands it; mvtap
uses every core of its worker, so give each actor the CPUs it should use
(``--cpus-per-actor``).
"""

import argparse
import pathlib

import numpy as np
import ray

import mvtap


def track_clip(tracker, clip, out_dir, grid_size=8):
    """Tracks one clip folder and writes OUT/<clip>.npz; returns its path."""
    clip = pathlib.Path(clip)
    frames = clip / "frames"
    video = mvtap.load_video(frames)
    kwargs = {}
    if (clip / "queries.csv").exists():
        kwargs["queries"] = mvtap.load_queries(clip / "queries.csv", frames)
    else:
        kwargs["grid_size"] = grid_size
    if (clip / "cameras.json").exists():
        kwargs["intrinsics"], kwargs["extrinsics"] = mvtap.load_cameras(
            clip / "cameras.json", frames
        )
    out = tracker.track(video, progress=False, **kwargs)
    path = pathlib.Path(out_dir) / f"{clip.name}.npz"
    np.savez(path, tracks=out.tracks, visibility=out.visibility, confidence=out.confidence)
    return str(path)


class TrackClips:
    """The actor: opens the tracker once, then tracks batches of clips."""

    def __init__(self, weights, out_dir, grid_size):
        self.tracker = mvtap.Tracker(weights) if weights else mvtap.Tracker.weight_free()
        self.out_dir = out_dir
        self.grid_size = grid_size

    def __call__(self, batch):
        outputs = [
            track_clip(self.tracker, clip, self.out_dir, self.grid_size)
            for clip in batch["clip"]
        ]
        return {"clip": batch["clip"], "output": np.array(outputs)}


def run(clips_dir, out_dir, weights=None, grid_size=8, actors=2, cpus_per_actor=1):
    """Tracks every clip folder under clips_dir on the running Ray instance;
    returns {clip folder: result file}."""
    out_dir = pathlib.Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    clips = sorted(str(p.resolve()) for p in pathlib.Path(clips_dir).iterdir() if p.is_dir())
    if not clips:
        raise SystemExit(f"{clips_dir}: no clip folders")
    results = (
        ray.data.from_items([{"clip": c} for c in clips])
        .map_batches(
            TrackClips,
            fn_constructor_kwargs={
                "weights": str(weights) if weights else None,
                "out_dir": str(out_dir),
                "grid_size": grid_size,
            },
            batch_size=1,
            concurrency=actors,
            num_cpus=cpus_per_actor,
        )
        .take_all()
    )
    return {r["clip"]: r["output"] for r in results}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("clips", help="folder of clip folders")
    p.add_argument("out", help="folder for the result files")
    p.add_argument("--weights", help=".safetensors / .pth / .ckpt (default: weight-free)")
    p.add_argument("--grid", type=int, default=8, help="grid queries for clips without queries.csv")
    p.add_argument("--actors", type=int, default=2)
    p.add_argument("--cpus-per-actor", type=float, default=1)
    p.add_argument("--address", help="a Ray cluster (default: a local instance)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local instance")
    args = p.parse_args()
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.num_cpus)
    done = run(args.clips, args.out, args.weights, args.grid, args.actors, args.cpus_per_actor)
    for clip, path in sorted(done.items()):
        print(f"{clip} -> {path}")


if __name__ == "__main__":
    main()
