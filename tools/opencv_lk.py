#!/usr/bin/env python3
"""OpenCV's pyramidal Lucas-Kanade per view: the baseline row of `mvtap quality`.

Reads a scene npz (`video` u8 (V, T, H, W, 3), `queries` f32 (V, N, 3) as
(t, x, y) pixels; a query frame >= T means "not queried in this view") and
writes a prediction npz that `mvtap eval --gt scene.npz --pred pred.npz`
scores: `tracks` f32 (V, T, N, 2) pixels, `visibility` and `confidence`
f32 (V, T, N).

Each view is tracked on its own, frame to frame, from every point's query
frame forwards to the last frame and backwards to the first, with
`cv2.calcOpticalFlowPyrLK` (21x21 window, maxLevel 2 = 3 pyramid levels,
30 iterations / 0.01 px). A step is visible when OpenCV's status is 1 and
its error (mean absolute intensity difference of the window, 0-255 grey)
is below --err-threshold; a step with status 0 keeps the previous
position. Confidence is 1 (visible) or 0, so `visibility * confidence >
0.6` is the visible decision. The default threshold, 16, was picked on the
fitting seeds of the occlusion model (see docs/klt.md), never on the
evaluation scenes.

Usage: tools/opencv_lk.py SCENE.npz PRED.npz [--err-threshold E]
Needs numpy and opencv-python-headless (pip install opencv-python-headless).
"""
import argparse
import sys

import cv2
import numpy as np

WINDOW = (21, 21)
MAX_LEVEL = 2
CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


def grey(frame):
    return cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)


def track_view(frames, queries, err_threshold):
    """frames (T, H, W) u8 grey, queries (N, 3); returns tracks (T, N, 2), vis (T, N)."""
    t_n = frames.shape[0]
    n = queries.shape[0]
    tracks = np.zeros((t_n, n, 2), np.float32)
    tracks[:] = queries[None, :, 1:3]
    vis = np.zeros((t_n, n), np.float32)
    qt = np.floor(queries[:, 0]).astype(np.int64)
    queried = qt < t_n
    for step in (1, -1):
        pos = queries[:, 1:3].astype(np.float32).copy()
        order = range(t_n) if step == 1 else range(t_n - 1, -1, -1)
        prev = None
        for f in order:
            if prev is not None:
                # Points already started in this direction move from prev to f.
                active = queried & ((qt < f) if step == 1 else (qt > f))
                idx = np.nonzero(active)[0]
                if idx.size:
                    p0 = pos[idx].reshape(-1, 1, 2)
                    p1, status, err = cv2.calcOpticalFlowPyrLK(
                        frames[prev], frames[f], p0, None,
                        winSize=WINDOW, maxLevel=MAX_LEVEL, criteria=CRITERIA)
                    status = status.reshape(-1).astype(bool)
                    err = err.reshape(-1)
                    p1 = p1.reshape(-1, 2)
                    ok = status & np.isfinite(p1).all(axis=1)
                    pos[idx[ok]] = p1[ok]
                    visible = ok & (err < err_threshold)
                    tracks[f, idx] = pos[idx]
                    vis[f, idx] = visible.astype(np.float32)
            start = queried & (qt == f)
            tracks[f, start] = pos[start]
            vis[f, start] = 1.0
            prev = f
    return tracks, vis


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("pred")
    ap.add_argument("--err-threshold", type=float, default=16.0)
    a = ap.parse_args()
    z = np.load(a.scene)
    video, queries = z["video"], z["queries"].astype(np.float32)
    v_n, t_n = video.shape[:2]
    n = queries.shape[1]
    tracks = np.zeros((v_n, t_n, n, 2), np.float32)
    vis = np.zeros((v_n, t_n, n), np.float32)
    for v in range(v_n):
        frames = np.stack([grey(video[v, t]) for t in range(t_n)])
        tracks[v], vis[v] = track_view(frames, queries[v], a.err_threshold)
    np.savez(a.pred, tracks=tracks, visibility=vis, confidence=vis.copy())
    return 0


if __name__ == "__main__":
    sys.exit(main())
