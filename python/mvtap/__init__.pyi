"""Type stubs of mvtap (the native module mvtap._mvtap).

Conventions everywhere: pixel centres at integer coordinates (the
top-left pixel's centre is (0, 0)); points as (x, y); queries as
(t, x, y), t the frame index (CoTracker's order); extrinsics
world-to-camera ``[R | t; 0 0 0 1]`` with OpenCV axes (x right, y down,
z forward); intrinsics the pinhole K in pixels. Arrays are row-major.
"""

import os
from typing import Callable, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Path = Union[str, "os.PathLike[str]"]
_Paths = Union[_Path, Sequence[_Path]]
_Progress = Union[None, bool, Callable[[int, int], Optional[bool]]]

class Error(Exception):
    """Any failure of mvtap; the message says which argument, shape or file."""

class InputError(Error, ValueError):
    """A bad argument or input: a shape, a dtype, a value, an option."""

class FileError(Error, OSError):
    """A file or folder could not be read."""

class FormatError(Error):
    """Weights, a checkpoint or another file is malformed or of an unknown kind."""

class CancelledError(Error):
    """The progress callable returned True."""

class Tracks:
    """Tracks of every query point in every view and frame (V is 1 for a
    single-view ``(T, H, W, 3)`` video)."""

    @property
    def tracks(self) -> npt.NDArray[np.float32]:
        """float32 (V, T, N, 2): (x, y) in pixels of each view."""
    @property
    def visibility(self) -> npt.NDArray[np.float32]:
        """float32 (V, T, N): probability that the point is visible (not occluded)."""
    @property
    def confidence(self) -> npt.NDArray[np.float32]:
        """float32 (V, T, N): probability that the estimate is within a few
        pixels (1 everywhere for the weight-free tracker)."""
    def visible(self, threshold: float = 0.6) -> npt.NDArray[np.bool_]:
        """bool (V, T, N): ``visibility * confidence > threshold`` (the rule
        of the ``visible`` column of ``mvtap track``'s CSV and JSON)."""

class FinalFrame:
    """One frame's final tracks from an online stream."""

    @property
    def frame(self) -> int:
        """The frame's index in the stream (0, 1, ...)."""
    @property
    def tracks(self) -> npt.NDArray[np.float32]:
        """float32 (V, N, 2): (x, y) in pixels of each view."""
    @property
    def visibility(self) -> npt.NDArray[np.float32]:
        """float32 (V, N): probability that the point is visible."""
    @property
    def confidence(self) -> npt.NDArray[np.float32]:
        """float32 (V, N): probability that the estimate is within a few pixels."""

class OnlineStream:
    """Frames pushed as they arrive, each frame's tracks returned once final
    (from ``Tracker.online``). Frames come back in order, each exactly once;
    for the learned models, stacked along a new axis 1 they are bit for bit
    what ``Tracker.track`` gives on the whole clip. The GIL is released
    during ``push`` and ``finish`` (Ctrl-C raises KeyboardInterrupt; the
    stream is then unusable); calls from several threads take turns."""

    @property
    def views(self) -> int: ...
    @property
    def points(self) -> int:
        """Query points per view so far."""
    @property
    def frames_pushed(self) -> int: ...
    def push(
        self,
        frames: npt.ArrayLike,
        intrinsics: Optional[npt.ArrayLike] = None,
        extrinsics: Optional[npt.ArrayLike] = None,
    ) -> List[FinalFrame]:
        """Pushes the next frame of every view: uint8 RGB (V, H, W, 3), or
        (H, W, 3) for one view (converted as ``track``'s video is).
        intrinsics (V, 3, 3) and extrinsics (V, 4, 4): this frame's
        cameras, given when the stream was opened with
        ``per_frame_cameras=True`` and only then. Returns the frames that
        became final (MV-TAP: after each window; CoTracker3 offline: all at
        ``finish``)."""
    def add_queries(self, queries: npt.ArrayLike) -> None:
        """Adds float (V, M, 3) (or (M, 3) for one view) queries (t, x, y)
        after every view's existing ones. InputError once they would change
        frames already returned (learned models: after the first window)."""
    def finish(self) -> List[FinalFrame]:
        """Ends the stream; returns every frame not returned yet."""

class Tracker:
    """A point tracker, opened once and used for many clips, from any
    number of threads at once (``track`` releases the GIL).

    ``Tracker(weights)``: weights from a path (``.safetensors``,
    memory-mapped; or a PyTorch checkpoint ``.pth`` / ``.pt`` / ``.ckpt``,
    e.g. the MV-TAP or CoTracker3 release) or from the bytes of such a
    file. The model (MV-TAP or CoTracker3 offline) is read from the weights.
    """

    def __init__(self, weights: Union[_Path, bytes, bytearray]) -> None: ...
    @staticmethod
    def weight_free() -> "Tracker":
        """Pyramidal Lucas-Kanade in each view, triangulated across the
        cameras with the occlusion model when intrinsics and extrinsics
        are given. Needs no weights."""
    @property
    def name(self) -> str:
        """``"mvtap"``, ``"cotracker3"`` or ``"weight-free"``."""
    def track(
        self,
        video: npt.ArrayLike,
        queries: Optional[npt.ArrayLike] = None,
        grid_size: int = 0,
        intrinsics: Optional[npt.ArrayLike] = None,
        extrinsics: Optional[npt.ArrayLike] = None,
        iters: int = 4,
        resolution: str = "model",
        precision: str = "exact",
        support_grid: int = 0,
        backward: bool = False,
        progress: _Progress = None,
    ) -> Tracks:
        """Tracks query points through a (multi-view) video.

        video: uint8 RGB (V, T, H, W, 3), or (T, H, W, 3) for one view.
            A C-contiguous uint8 array is used without a copy; other
            integer arrays (values 0..255), torch tensors on the CPU and
            lists are converted once. Floats are refused.
        queries: float (V, N, 3), or (N, 3) for one view: (t, x, y) in
            pixels of that view; t = T means "not queried in this view".
            Point n of every view is the same scene point.
        grid_size: when queries is None, CoTracker's grid: a
            grid_size x grid_size grid on frame 0 of each view, queried in
            that view only (N = V * grid_size**2).
        intrinsics: float (V, 3, 3) or (V, T, 3, 3), pinhole K in pixels.
        extrinsics: float (V, 4, 4) or (V, T, 4, 4), world-to-camera.
            Given together with intrinsics, or neither.
        iters: refinement iterations per window (>= 1; the releases use 4).
        resolution: "model" (the weights' training size), "native" (the
            frames as given) or "HxW" (e.g. "384x512").
        precision: "exact" (float32, bit-identical for any thread count)
            or "fast" (bf16 products where the CPU has a bf16 unit).
        support_grid: side of CoTracker's grid of helper points tracked
            with the queries and dropped from the output (0: none; <= 64).
        backward: also track the time-reversed video, so that frames
            before each query frame get real tracks (twice the time).
        progress: None: a tqdm bar when tqdm is installed and stderr is a
            terminal; False: none; or callable(done, total), called as the
            run goes (done == 0 first, done == total last) that may return
            True to cancel (CancelledError). An exception it raises stops
            the run and is raised from track; Ctrl-C raises
            KeyboardInterrupt within one window.

        Returns the tracks at the video's own resolution. Raises
        InputError (a ValueError) for bad arguments or input.
        """

    def online(
        self,
        height: int,
        width: int,
        queries: npt.ArrayLike,
        views: Optional[int] = None,
        intrinsics: Optional[npt.ArrayLike] = None,
        extrinsics: Optional[npt.ArrayLike] = None,
        distortion: Optional[npt.ArrayLike] = None,
        per_frame_cameras: bool = False,
        iters: int = 4,
        resolution: str = "model",
        precision: str = "exact",
    ) -> OnlineStream:
        """Opens an online stream of height x width frames.

        queries: float (V, N, 3), or (N, 3) for one view: (t, x, y), t the
            stream's frame index (as ``track``'s).
        views: V (default: from queries; given, it must agree).
        intrinsics: float (V, 3, 3), extrinsics (V, 4, 4) world-to-camera,
            distortion (V, 5) OpenCV (k1, k2, p1, p2, k3): cameras that do
            not move, given together; or per_frame_cameras=True and each
            push brings its frame's intrinsics and extrinsics.
        iters, resolution, precision: as for ``track``.

        The stream holds what it needs (the network is shared, not
        copied). Raises InputError for bad arguments, and for trackers
        without an online mode.
        """

def load_video(path: _Paths, views: Optional[List[str]] = None) -> npt.NDArray[np.uint8]:
    """Reads a clip's frames: uint8 (V, T, H, W, 3).

    path: a folder with one subfolder of PNG/JPEG frames per view (frames
    in natural name order: 2.png before 10.png), a folder of video files
    (one per view, decoded by ffmpeg, which must be on PATH), or a list
    with one frame folder or video file per view. views: which views, in
    this order, by folder name or file stem (default: all, in natural
    name order).
    """

def load_cameras(
    path: _Path, video: Union[_Paths, npt.ArrayLike], views: Optional[List[str]] = None
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Reads cameras: (intrinsics float32 (V, T, 3, 3), extrinsics float32
    (V, T, 4, 4) world-to-camera).

    path: a COLMAP text model folder (cameras.txt + images.txt), an
    OpenCV YAML folder (intri.yml + extri.yml) or an mvtap JSON file,
    detected by content. video: what the file's views are matched with:
    the frames' path(s) as given to load_video (view names and, for
    COLMAP, frame file names; nothing is decoded) with the same views, or
    the video array (views named "0", "1", ...). Cameras with lens
    distortion raise InputError (track takes pinhole cameras).
    """

def load_queries(
    path: _Path, video: Union[_Paths, npt.ArrayLike], views: Optional[List[str]] = None
) -> npt.NDArray[np.float32]:
    """Reads query points: float32 (V, N, 3) as (t, x, y).

    path: CSV with a header naming view,t,x,y (and optionally point), or
    JSON (a list of {"view", "t", "x", "y", "point"} objects). video: as
    for load_cameras (view names, frame count and size are checked).
    """
