"""mvtap: multi-view point tracking (MV-TAP, CoTracker3 offline, and a
weight-free KLT tracker) in pure Rust, on numpy arrays.

    import mvtap
    tracker = mvtap.Tracker("weights.safetensors")   # or Tracker.weight_free()
    out = tracker.track(video, queries)               # video uint8 (V, T, H, W, 3)
    out.tracks, out.visibility, out.confidence, out.visible()

Conventions: pixels with centres at integer coordinates, points as (x, y),
queries as (t, x, y) (CoTracker's order), extrinsics world-to-camera.
See the stub file (``__init__.pyi``) for every shape and dtype.
"""

from ._mvtap import (
    CancelledError,
    Error,
    FileError,
    FinalFrame,
    FormatError,
    InputError,
    OnlineStream,
    Tracker,
    Tracks,
    __version__,
    load_cameras,
    load_queries,
    load_video,
)

__all__ = [
    "CancelledError",
    "Error",
    "FileError",
    "FinalFrame",
    "FormatError",
    "InputError",
    "OnlineStream",
    "Tracker",
    "Tracks",
    "__version__",
    "load_cameras",
    "load_queries",
    "load_video",
]
