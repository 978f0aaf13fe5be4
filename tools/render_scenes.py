#!/usr/bin/env python3
"""An independent multi-view scene renderer (numpy ray caster) for mvtap.

Writes scene npz files that `mvtap track --input` and `mvtap eval --gt`
read (the layout of `mvtap synth`, docs/synth.md "Output"), rendered by a
program that shares no code or scene design with the Rust generator
(src/synth): a room with a textured floor and walls, 5-12 rigid objects
(spheres, boxes, cylinders) that roll, slide, hover, tumble or are thrown
across it, a static (or slowly moving) rig of pinhole cameras standing
around it like tripods, a sun with ray-traced cast shadows, and a camera
model with exposure, white balance, vignetting, gamma and sensor noise.

Conventions (those of mvtap, src/scene.rs): world z up, ground at z = 0;
pixel (i, j) covers [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5], so points are
(x, y) with the pixel centre at integer coordinates; intrinsics
K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; extrinsics world-to-camera
[R | t; 0 0 0 1] with OpenCV axes (x right, y down, z forward).

Ground truth: N points on the objects' surfaces (and some on the floor)
that move with their object. A point is visible in a view at a frame when
its projection is in the image (-0.5 <= x < W - 0.5, -0.5 <= y < H - 0.5),
it is in front of the camera, its surface faces the camera, and the ray
from the camera centre through it hits that same surface first, at the
point's own distance (relative tolerance 1e-3).

Usage:
  python3 tools/render_scenes.py --seed 1 --output scene.npz \
      [--views 4 --frames 24 --size 240x320 --points 256 --textures DIR] \
      [--preview preview.png]
  python3 tools/render_scenes.py --seed 1 --count 8 --outdir DIR --textures DIR

--textures DIR: photographs (png/jpg, e.g. the images bundled in the
scikit-image wheel, skimage/data/) used as surface textures next to the
procedural ones; without it, procedural textures only.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

try:
    from PIL import Image, ImageDraw
except ImportError:  # pragma: no cover - tool dependency
    sys.exit("render_scenes.py needs Pillow: pip install Pillow numpy")

FPS = 24.0
GRAVITY = 9.81
NEAR = 0.05
VIS_TOL = 1e-3
INF = np.float64(np.inf)

# ----------------------------------------------------------------- textures


def srgb_to_linear(a):
    return np.power(np.clip(a, 0.0, 1.0), 2.2)


class Texture:
    """An RGB image (linear) with a box-filtered mip pyramid, laid on a
    surface so that its width spans `size_m` metres, mirrored at its edges
    (seamless tiling)."""

    def __init__(self, name, rgb, size_m):
        self.name = name
        self.size_m = float(size_m)
        levels = [np.ascontiguousarray(rgb, dtype=np.float32)]
        while min(levels[-1].shape[:2]) >= 8:
            a = levels[-1]
            h, w = a.shape[0] // 2 * 2, a.shape[1] // 2 * 2
            a = a[:h, :w]
            levels.append(0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]))
        self.levels = levels
        self.texels_per_m = rgb.shape[1] / self.size_m

    def sample(self, u, v, footprint):
        """Colour at surface coordinates (u, v) in metres; `footprint` is the
        size of one ray sample on the surface, in metres (picks the mip level)."""
        out = np.empty(u.shape + (3,), np.float32)
        lev = np.log2(np.maximum(footprint * self.texels_per_m, 1.0))
        lev = np.clip(np.round(lev).astype(np.int64), 0, len(self.levels) - 1)
        for l in np.unique(lev):
            m = lev == l
            img = self.levels[l]
            h, w = img.shape[:2]
            scale = self.texels_per_m / (2**l)
            x = u[m] * scale - 0.5
            y = v[m] * scale - 0.5
            x0, y0 = np.floor(x), np.floor(y)
            fx, fy = (x - x0)[:, None], (y - y0)[:, None]
            x0, y0 = x0.astype(np.int64), y0.astype(np.int64)

            def mirror(i, n):
                i = np.mod(i, 2 * n)
                return np.where(i >= n, 2 * n - 1 - i, i)

            xa, xb = mirror(x0, w), mirror(x0 + 1, w)
            ya, yb = mirror(y0, h), mirror(y0 + 1, h)
            out[m] = (
                img[ya, xa] * (1 - fx) * (1 - fy)
                + img[ya, xb] * fx * (1 - fy)
                + img[yb, xa] * (1 - fx) * fy
                + img[yb, xb] * fx * fy
            )
        return out


def value_noise(rng, size, octaves=5, base=4):
    """Fractal value noise in [0, 1], (size, size)."""
    acc = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = base * 2**o
        grid = rng.random((cells + 1, cells + 1)).astype(np.float32)
        img = Image.fromarray(grid, mode="F").resize((size, size), Image.BICUBIC)
        acc += amp * np.asarray(img, np.float32)
        total += amp
        amp *= 0.55
    acc /= total
    lo, hi = np.percentile(acc, [1, 99])
    return np.clip((acc - lo) / max(hi - lo, 1e-6), 0, 1)


def random_colour(rng, lo=0.1, hi=0.9):
    return rng.uniform(lo, hi, 3).astype(np.float32)


def procedural_texture(rng, kind, size=512):
    """A procedural RGB texture (linear, (size, size, 3)) of `kind`."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    c1, c2 = random_colour(rng), random_colour(rng)
    grain = value_noise(rng, size, octaves=4, base=16)[..., None]
    if kind == "noise":
        n = value_noise(rng, size, octaves=6, base=int(rng.integers(3, 8)))[..., None]
        img = c1 * n + c2 * (1 - n)
    elif kind == "checker":
        cells = int(rng.integers(4, 13))
        chk = ((np.floor(xx * cells) + np.floor(yy * cells)) % 2)[..., None]
        img = c1 * chk + c2 * (1 - chk)
    elif kind == "stripes":
        ang = rng.uniform(0, math.pi)
        freq = rng.uniform(5, 20)
        s = np.sin(2 * math.pi * freq * (xx * math.cos(ang) + yy * math.sin(ang)))
        duty = rng.uniform(-0.5, 0.5)
        m = (s > duty).astype(np.float32)[..., None]
        img = c1 * m + c2 * (1 - m)
    elif kind == "dots":
        cells = int(rng.integers(5, 14))
        fx, fy = (xx * cells) % 1 - 0.5, (yy * cells) % 1 - 0.5
        rad = rng.uniform(0.2, 0.4)
        m = ((fx**2 + fy**2) < rad**2).astype(np.float32)[..., None]
        img = c1 * m + c2 * (1 - m)
    else:
        raise ValueError(kind)
    img = img * (0.8 + 0.4 * grain)  # surface grain: no perfectly flat patches
    return np.clip(img, 0, 1).astype(np.float32)


PROCEDURAL_KINDS = ["noise", "checker", "stripes", "dots"]


def load_photos(directory, max_side=512):
    """(name, linear RGB float32) of every png/jpg in `directory`."""
    photos = []
    for f in sorted(os.listdir(directory)):
        if not f.lower().endswith((".png", ".jpg", ".jpeg")):
            continue
        img = Image.open(os.path.join(directory, f)).convert("RGB")
        s = max_side / max(img.size)
        if s < 1:
            img = img.resize((max(8, int(img.size[0] * s)), max(8, int(img.size[1] * s))), Image.LANCZOS)
        a = np.asarray(img, np.float32) / 255.0
        grey = max(np.abs(a[..., 0] - a[..., 1]).mean(), np.abs(a[..., 1] - a[..., 2]).mean()) < 0.01
        photos.append((os.path.splitext(f)[0], srgb_to_linear(a), grey))
    return photos


def pick_texture(rng, photos, size_range, photo_share):
    size_m = rng.uniform(*size_range)
    if photos and rng.random() < photo_share:
        name, img, grey = photos[int(rng.integers(len(photos)))]
        if grey:  # tint grey photographs (grass, gravel, brick...) with a colour
            img = img * (0.35 + 0.65 * random_colour(rng, 0.3, 1.0))
        return Texture("photo:" + name, img, size_m)
    kind = PROCEDURAL_KINDS[int(rng.integers(len(PROCEDURAL_KINDS)))]
    return Texture("procedural:" + kind, procedural_texture(rng, kind), size_m)


# ---------------------------------------------------------------- geometry


def rot_axis_angle(axis, angle):
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s, C = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def dot(a, b):
    return np.einsum("ij,ij->i", a, b)


class Shape:
    """A convex solid in its local frame; rays (o, d) in local coordinates,
    d of unit length; returns the entry distance (inf where missed)."""

    kind = ""

    def entry(self, o, d):
        raise NotImplementedError

    def normal(self, p):
        raise NotImplementedError

    def uv(self, p, n):
        raise NotImplementedError

    def sample(self, rng, k):
        raise NotImplementedError


class Sphere(Shape):
    kind = "sphere"

    def __init__(self, r):
        self.r = r
        self.bound = r
        self.low = r  # height of the centre when resting on the floor

    def entry(self, o, d):
        b = dot(o, d)
        c = dot(o, o) - self.r**2
        disc = b * b - c
        s = np.sqrt(np.maximum(disc, 0))
        t = -b - s
        return np.where((disc >= 0) & (t > 1e-6), t, INF)

    def normal(self, p):
        return p / np.linalg.norm(p, axis=1, keepdims=True)

    def uv(self, p, n):
        lon = np.arctan2(n[:, 1], n[:, 0])
        lat = np.arccos(np.clip(n[:, 2], -1, 1))
        return lon * self.r, lat * self.r

    def area(self):
        return 4 * math.pi * self.r**2

    def sample(self, rng, k):
        n = rng.normal(size=(k, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return n * self.r, n


class Box(Shape):
    kind = "box"

    def __init__(self, half):
        self.half = np.asarray(half, np.float64)
        self.bound = float(np.linalg.norm(self.half))
        self.low = float(self.half[2])

    def entry(self, o, d):
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(np.abs(d) < 1e-12, 1e-12, d)
            t1 = (-self.half - o) * inv
            t2 = (self.half - o) * inv
        tmin = np.minimum(t1, t2).max(axis=1)
        tmax = np.maximum(t1, t2).min(axis=1)
        return np.where((tmax >= tmin) & (tmin > 1e-6), tmin, INF)

    def normal(self, p):
        r = np.abs(p) / self.half
        axis = np.argmax(r, axis=1)
        n = np.zeros_like(p)
        n[np.arange(len(p)), axis] = np.sign(p[np.arange(len(p)), axis])
        return n

    def uv(self, p, n):
        ax = np.argmax(np.abs(n), axis=1)
        # planar projection per face, offset per face so faces differ
        u = np.where(ax == 0, p[:, 1], p[:, 0]) + 3.1 * ax + 1.7 * (n.sum(axis=1) > 0)
        v = np.where(ax == 2, p[:, 1], p[:, 2])
        return u, v

    def area(self):
        a, b, c = self.half
        return 8 * (a * b + b * c + a * c)

    def sample(self, rng, k):
        a, b, c = self.half
        areas = np.array([b * c, b * c, a * c, a * c, a * b, a * b])
        face = rng.choice(6, size=k, p=areas / areas.sum())
        p = rng.uniform(-1, 1, size=(k, 3)) * self.half
        axis = face // 2
        sign = np.where(face % 2 == 0, 1.0, -1.0)
        p[np.arange(k), axis] = sign * self.half[axis]
        n = np.zeros((k, 3))
        n[np.arange(k), axis] = sign
        return p, n


class Cylinder(Shape):
    """Axis along local z, radius r, from z = -h to z = h."""

    kind = "cylinder"

    def __init__(self, r, h):
        self.r, self.h = r, h
        self.bound = math.hypot(r, h)
        self.low = h

    def entry(self, o, d):
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1]
        c = o[:, 0] ** 2 + o[:, 1] ** 2 - self.r**2
        disc = b * b - a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = (-b - np.sqrt(np.maximum(disc, 0))) / np.where(a < 1e-12, 1e-12, a)
        z = o[:, 2] + ts * d[:, 2]
        side = np.where((disc >= 0) & (a > 1e-12) & (ts > 1e-6) & (np.abs(z) <= self.h), ts, INF)
        with np.errstate(divide="ignore", invalid="ignore"):
            dz = np.where(np.abs(d[:, 2]) < 1e-12, 1e-12, d[:, 2])
            cap_z = np.where(o[:, 2] > 0, self.h, -self.h)
            tc = (cap_z - o[:, 2]) / dz
        x = o[:, 0] + tc * d[:, 0]
        y = o[:, 1] + tc * d[:, 1]
        cap = np.where((tc > 1e-6) & (x * x + y * y <= self.r**2) & (np.abs(o[:, 2]) > self.h), tc, INF)
        return np.minimum(side, cap)

    def normal(self, p):
        radial = np.hypot(p[:, 0], p[:, 1]) / self.r
        on_cap = np.abs(p[:, 2]) / self.h > radial
        n = np.zeros_like(p)
        n[:, 0] = np.where(on_cap, 0, p[:, 0])
        n[:, 1] = np.where(on_cap, 0, p[:, 1])
        n[:, 2] = np.where(on_cap, np.sign(p[:, 2]), 0)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def uv(self, p, n):
        on_cap = np.abs(n[:, 2]) > 0.5
        ang = np.arctan2(p[:, 1], p[:, 0]) * self.r
        u = np.where(on_cap, p[:, 0] + 2.3 * np.sign(n[:, 2]), ang)
        v = np.where(on_cap, p[:, 1], p[:, 2])
        return u, v

    def area(self):
        return 2 * math.pi * self.r * 2 * self.h + 2 * math.pi * self.r**2

    def sample(self, rng, k):
        side_area = 2 * math.pi * self.r * 2 * self.h
        cap_area = 2 * math.pi * self.r**2
        on_side = rng.random(k) < side_area / (side_area + cap_area)
        ang = rng.uniform(0, 2 * math.pi, k)
        rad = self.r * np.sqrt(rng.random(k))
        sign = np.where(rng.random(k) < 0.5, 1.0, -1.0)
        p = np.where(
            on_side[:, None],
            np.stack([self.r * np.cos(ang), self.r * np.sin(ang), rng.uniform(-self.h, self.h, k)], 1),
            np.stack([rad * np.cos(ang), rad * np.sin(ang), sign * self.h], 1),
        )
        n = np.where(
            on_side[:, None],
            np.stack([np.cos(ang), np.sin(ang), np.zeros(k)], 1),
            np.stack([np.zeros(k), np.zeros(k), sign], 1),
        )
        return p, n


class Plane:
    """A static plane n . p = offset seen from the side n points to, limited
    to |coord(axis)| <= extent[axis] when given; (u, v) = two world axes."""

    def __init__(self, name, normal, offset, uv_axes, texture, limits):
        self.name = name
        self.n = np.asarray(normal, np.float64)
        self.offset = offset
        self.uv_axes = uv_axes
        self.texture = texture
        self.limits = limits  # list of (axis, lo, hi)

    def entry(self, o, d):
        dn = d @ self.n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.offset - o @ self.n) / np.where(np.abs(dn) < 1e-12, -1e-12, dn)
        ok = (dn < 0) & (t > 1e-6)
        for axis, lo, hi in self.limits:
            c = o[:, axis] + t * d[:, axis]
            ok &= (c >= lo) & (c <= hi)
        return np.where(ok, t, INF)


class Body:
    """A rigid object: shape, surface, motion (centre (T, 3), rotation
    local-to-world (T, 3, 3))."""

    def __init__(self, shape, texture, tint, specular, centres, rotations, motion):
        self.shape = shape
        self.texture = texture
        self.tint = tint
        self.specular = specular
        self.centres = centres
        self.rotations = rotations
        self.motion = motion


# ----------------------------------------------------------------- the scene


def make_bodies(rng, frames, photos, count):
    """`count` objects with trajectories that do not interpenetrate."""
    bodies = []
    tries = 0
    while len(bodies) < count and tries < 400:
        tries += 1
        k = rng.random()
        if k < 0.4:
            shape = Sphere(rng.uniform(0.22, 0.65))
        elif k < 0.7:
            shape = Box(rng.uniform(0.15, 0.6, 3))
        else:
            shape = Cylinder(rng.uniform(0.15, 0.45), rng.uniform(0.2, 0.7))
        motion = rng.choice(["roll", "slide", "hover", "tumble", "throw"], p=[0.25, 0.25, 0.2, 0.15, 0.15])
        # balls roll, other shapes slide on their base
        if motion in ("roll", "slide"):
            motion = "roll" if shape.kind == "sphere" else "slide"
        ts = np.arange(frames, dtype=np.float64)
        start = rng.uniform(-2.2, 2.2, 2)
        # many objects cross the middle of the room (where the cameras look)
        if rng.random() < 0.6:
            target = -start * rng.uniform(0.3, 1.0) + rng.normal(0, 0.5, 2)
            heading = target - start
            heading /= max(np.linalg.norm(heading), 1e-6)
        else:
            a = rng.uniform(0, 2 * math.pi)
            heading = np.array([math.cos(a), math.sin(a)])
        speed = rng.uniform(0.015, 0.09)  # metres per frame (0.4-2.2 m/s at 24 fps)
        xy = start[None] + ts[:, None] * speed * heading[None]
        base = random_rotation(rng) if motion in ("hover", "tumble", "throw") else rot_axis_angle([0, 0, 1], rng.uniform(0, 2 * math.pi))
        rotations = np.empty((frames, 3, 3))
        if motion == "roll":
            axis = np.array([-heading[1], heading[0], 0.0])
            for t in range(frames):
                rotations[t] = rot_axis_angle(axis, t * speed / shape.r) @ base
            z = np.full(frames, shape.low)
        elif motion == "slide":
            spin = rng.uniform(-0.12, 0.12)
            for t in range(frames):
                rotations[t] = rot_axis_angle([0, 0, 1], t * spin) @ base
            z = np.full(frames, shape.low)
        else:
            axis = rng.normal(size=3)
            spin = rng.uniform(0.03, 0.18) * (1 if motion != "hover" else 0.4)
            for t in range(frames):
                rotations[t] = rot_axis_angle(axis, t * spin) @ base
            if motion == "throw":
                sec = ts / FPS
                z0 = shape.bound + rng.uniform(0.0, 0.4)
                dur = frames / FPS
                vz_min = (0.5 * GRAVITY * dur**2 - (z0 - shape.bound) - 0.05) / dur
                vz = max(vz_min, rng.uniform(2.0, 4.5))
                z = z0 + vz * sec - 0.5 * GRAVITY * sec**2
            else:
                z = rng.uniform(0.6, 1.8) + 0.1 * np.sin(ts * rng.uniform(0.1, 0.3) + rng.uniform(0, 6))
                z = np.maximum(z, shape.bound + 0.02)
        centres = np.concatenate([xy, z[:, None]], axis=1)
        if np.abs(centres[:, :2]).max() > 6.0:
            continue
        ok = True
        for b in bodies:
            gap = np.linalg.norm(b.centres - centres, axis=1).min()
            if gap < 1.02 * (b.shape.bound + shape.bound):
                ok = False
                break
        if not ok:
            continue
        texture = pick_texture(rng, photos, (0.4, 1.6), 0.6)
        tint = np.float32(rng.uniform(0.85, 1.15))
        specular = float(rng.uniform(0.0, 0.25))
        bodies.append(Body(shape, texture, tint, specular, centres, rotations, str(motion)))
    return bodies


def look_at(centre, target, roll):
    f = target - centre
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    down = np.cross(f, r)
    c, s = math.cos(roll), math.sin(roll)
    r, down = c * r + s * down, -s * r + c * down
    R = np.stack([r, down, f])
    E = np.eye(4)
    E[:3, :3] = R
    E[:3, 3] = -R @ centre
    return E


def make_rig(rng, views, frames, height, width, moving):
    """Tripod cameras around the room: azimuth gaps 25-110 degrees, 4.5-9 m
    from the middle, 0.8-3.5 m high, horizontal field of view 40-72 degrees,
    a small roll, an off-centre principal point; `moving`: some cameras dolly
    slowly (0.2-0.7 m over the clip) while keeping their aim."""
    az = rng.uniform(0, 2 * math.pi)
    K = np.zeros((views, frames, 3, 3))
    E = np.zeros((views, frames, 4, 4))
    cams = []
    for v in range(views):
        if v > 0:
            az += math.radians(rng.uniform(25, 110))
        dist = rng.uniform(4.5, 9.0)
        hgt = rng.uniform(0.8, 3.5)
        centre = np.array([dist * math.cos(az), dist * math.sin(az), hgt])
        target = np.array([*rng.normal(0, 0.5, 2), rng.uniform(0.2, 0.8)])
        hfov = math.radians(rng.uniform(40, 72))
        fx = (width / 2) / math.tan(hfov / 2)
        fy = fx * rng.uniform(0.997, 1.003)
        cx = (width - 1) / 2 + rng.normal(0, 3)
        cy = (height - 1) / 2 + rng.normal(0, 3)
        roll = math.radians(rng.normal(0, 1.5))
        dolly = np.zeros(3)
        if moving and rng.random() < 0.6:
            dir_ = rng.normal(size=3)
            dir_[2] *= 0.3
            dolly = dir_ / np.linalg.norm(dir_) * rng.uniform(0.2, 0.7)
        for t in range(frames):
            a = t / max(frames - 1, 1)
            K[v, t] = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
            E[v, t] = look_at(centre + a * dolly, target, roll)
        cams.append(
            dict(
                azimuth_deg=math.degrees(az) % 360,
                distance=dist,
                height=hgt,
                hfov_deg=math.degrees(hfov),
                roll_deg=math.degrees(roll),
                dolly_m=float(np.linalg.norm(dolly)),
            )
        )
    return K, E, cams


class World:
    def __init__(self, rng, frames, photos):
        self.frames = frames
        count = int(rng.integers(5, 13))
        self.bodies = make_bodies(rng, frames, photos, count)
        half = rng.uniform(11, 15)
        wall_h = rng.uniform(4, 7)
        floor = pick_texture(rng, photos, (1.5, 4.0), 0.7)
        self.planes = [Plane("floor", [0, 0, 1], 0.0, (0, 1), floor, [(0, -half, half), (1, -half, half)])]
        for i, (n, axes) in enumerate(
            [([1, 0, 0], (1, 2)), ([-1, 0, 0], (1, 2)), ([0, 1, 0], (0, 2)), ([0, -1, 0], (0, 2))]
        ):
            tex = pick_texture(rng, photos, (2.0, 5.0), 0.7)
            axis = int(np.argmax(np.abs(n)))
            other = 1 - axis if axis < 2 else 0
            self.planes.append(
                Plane("wall%d" % i, n, -half, axes, tex, [(other, -half, half), (2, 0.0, wall_h)])
            )
        el = math.radians(rng.uniform(30, 70))
        az = rng.uniform(0, 2 * math.pi)
        self.sun = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        self.sun_rgb = np.array([1.0, rng.uniform(0.93, 1.0), rng.uniform(0.82, 0.95)], np.float32) * rng.uniform(0.8, 1.0)
        self.ambient = np.array([rng.uniform(0.85, 0.95), 0.95, 1.0], np.float32) * rng.uniform(0.2, 0.4)
        self.room = dict(half=half, wall_height=wall_h)

    # surfaces: 0 .. P-1 planes, P + k body k
    def first_hit(self, o, d, frame, skip=None, any_hit=False, bodies_only=False):
        """Nearest entry (t, surface id) of rays o + t d (per-ray origins
        (M, 3) or one (3,)), d unit (M, 3); `skip`: (M,) surface id ignored
        per ray; `any_hit`: stop caring about order (shadow rays)."""
        m = len(d)
        shared = np.ndim(o) == 1  # primary rays: one origin, cheaper bounds
        if shared:
            o = np.asarray(o, np.float64)
        best = np.full(m, INF)
        ids = np.full(m, -1, np.int64)
        P = len(self.planes)
        if not bodies_only:
            for i, pl in enumerate(self.planes):
                t = pl.entry(np.broadcast_to(o, d.shape), d)
                if skip is not None:
                    t = np.where(skip == i, INF, t)
                better = t < best
                best[better], ids[better] = t[better], i
        for k, b in enumerate(self.bodies):
            c = b.centres[frame]
            oc = o - c
            if shared:
                bb = d @ oc
                cc = oc @ oc - b.shape.bound**2
            else:
                bb = dot(oc, d)
                cc = dot(oc, oc) - b.shape.bound**2
            disc = bb * bb - cc
            cand = (disc >= 0) & (-bb + np.sqrt(np.maximum(disc, 0)) > 0)
            cand &= -bb - np.sqrt(np.maximum(disc, 0)) < best
            if skip is not None:
                cand &= skip != P + k
            idx = np.nonzero(cand)[0]
            if len(idx) == 0:
                continue
            R = b.rotations[frame]
            ol = np.broadcast_to(oc @ R, (len(idx), 3)) if shared else oc[idx] @ R
            t = b.shape.entry(ol, d[idx] @ R)
            better = t < best[idx]
            best[idx[better]] = t[better]
            ids[idx[better]] = P + k
        return best, ids

    def surface(self, sid, p, frame):
        """World normal, and (u, v) in metres, of points p on surface sid."""
        P = len(self.planes)
        if sid < P:
            pl = self.planes[sid]
            n = np.broadcast_to(pl.n, p.shape)
            return n, p[:, pl.uv_axes[0]], p[:, pl.uv_axes[1]]
        b = self.bodies[sid - P]
        R = b.rotations[frame]
        local = (p - b.centres[frame]) @ R
        nl = b.shape.normal(local)
        u, v = b.shape.uv(local, nl)
        return nl @ R.T, u, v

    def texture(self, sid):
        P = len(self.planes)
        return self.planes[sid].texture if sid < P else self.bodies[sid - P].texture


def sky(d):
    up = np.clip(d[:, 2], 0, 1)[:, None]
    return (np.array([0.75, 0.82, 0.9]) * (1 - up) + np.array([0.35, 0.5, 0.8]) * up).astype(np.float32)


def render_view(world, K, E, frame, height, width, ss, cam_fx):
    """Linear radiance (H, W, 3) of one camera at one frame, ss x ss rays
    per pixel averaged."""
    off = (np.arange(ss) + 0.5) / ss - 0.5
    ys = (np.arange(height)[:, None] + off[None, :]).reshape(-1)
    xs = (np.arange(width)[:, None] + off[None, :]).reshape(-1)
    X, Y = np.meshgrid(xs, ys)
    dc = np.stack([(X - K[0, 2]) / K[0, 0], (Y - K[1, 2]) / K[1, 1], np.ones_like(X)], -1).reshape(-1, 3)
    dc /= np.linalg.norm(dc, axis=1, keepdims=True)
    R, t = E[:3, :3], E[:3, 3]
    origin = -R.T @ t
    d = dc @ R  # = (R^T dc^T)^T
    best, ids = world.first_hit(origin, d, frame)
    col = np.zeros((len(d), 3), np.float32)
    miss = ids < 0
    col[miss] = sky(d[miss])
    hit = ~miss
    p = origin + best[:, None] * d
    normal = np.zeros_like(d)
    albedo = np.zeros((len(d), 3), np.float32)
    spec = np.zeros(len(d))
    P = len(world.planes)
    order = np.argsort(ids, kind="stable")
    sids, starts = np.unique(ids[order], return_index=True)
    bounds = list(starts[1:]) + [len(order)]
    for sid, lo, hi in zip(sids, starts, bounds):
        if sid < 0:
            continue
        m = order[lo:hi]
        n, u, v = world.surface(sid, p[m], frame)
        cos = np.abs(dot(n, d[m]))
        footprint = best[m] / (cam_fx * ss) / np.maximum(cos, 0.25)
        albedo[m] = world.texture(sid).sample(u, v, footprint)
        if sid >= P:
            b = world.bodies[sid - P]
            albedo[m] *= b.tint
            spec[m] = b.specular
        normal[m] = n
    # sun: Lambert and a weak Blinn-Phong highlight, with cast shadows
    L = world.sun
    ndl = np.clip(normal @ L, 0, None)
    lit = hit & (ndl > 0)
    idx = np.nonzero(lit)[0]
    shadow = np.zeros(len(d))
    if len(idx):
        so = p[idx] + normal[idx] * 1e-4
        sd = np.broadcast_to(L, so.shape).copy()
        # convex bodies cannot shadow themselves where n.L > 0; planes cast none
        st, _ = world.first_hit(so, sd, frame, skip=ids[idx], bodies_only=True)
        shadow[idx] = np.isfinite(st)
    direct = (ndl * (1 - shadow))[:, None] * world.sun_rgb
    h = L[None] - d
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    hl = np.clip(dot(normal, h), 0, 1) ** 40 * spec * ndl * (1 - shadow)
    col[hit] = (albedo * (world.ambient + direct) + hl[:, None] * world.sun_rgb)[hit]
    img = col.reshape(height, ss, width, ss, 3).mean(axis=(1, 3))
    return img


# ------------------------------------------------------------ ground truth


def sample_points(rng, world, count):
    """`count` candidate points: (surface id (N,), local position (N, 3),
    local normal (N, 3)); 75% on bodies (uniform by area), 25% on the floor
    within 4.5 m of the middle."""
    P = len(world.planes)
    n_obj = int(round(count * 0.75)) if world.bodies else 0
    areas = np.array([b.shape.area() for b in world.bodies])
    owner = rng.choice(len(world.bodies), size=n_obj, p=areas / areas.sum()) if n_obj else np.zeros(0, int)
    sid = np.empty(count, np.int64)
    pos = np.empty((count, 3))
    nor = np.empty((count, 3))
    for k in range(len(world.bodies)):
        m = np.nonzero(owner == k)[0]
        if len(m):
            pp, nn = world.bodies[k].shape.sample(rng, len(m))
            sid[m], pos[m], nor[m] = P + k, pp, nn
    g = count - n_obj
    r = 4.5 * np.sqrt(rng.random(g))
    a = rng.uniform(0, 2 * math.pi, g)
    sid[n_obj:] = 0
    pos[n_obj:] = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(g)], 1)
    nor[n_obj:] = [0, 0, 1]
    return sid, pos, nor


def world_points(world, sid, pos, nor, frame):
    P = len(world.planes)
    wp, wn = pos.copy(), nor.copy()
    for k, b in enumerate(world.bodies):
        m = sid == P + k
        R, c = b.rotations[frame], b.centres[frame]
        wp[m] = pos[m] @ R.T + c
        wn[m] = nor[m] @ R.T
    return wp, wn


def ground_truth(world, K, E, sid, pos, nor, height, width):
    """Tracks (V, T, N, 2), visibility (V, T, N), world points (T, N, 3)."""
    V, T = K.shape[:2]
    N = len(sid)
    tracks = np.zeros((V, T, N, 2))
    vis = np.zeros((V, T, N), bool)
    pts = np.zeros((T, N, 3))
    for t in range(T):
        wp, wn = world_points(world, sid, pos, nor, t)
        pts[t] = wp
        for v in range(V):
            R, tr = E[v, t, :3, :3], E[v, t, :3, 3]
            pc = wp @ R.T + tr
            z = pc[:, 2]
            zc = np.maximum(z, NEAR)
            x = K[v, t, 0, 0] * pc[:, 0] / zc + K[v, t, 0, 2]
            y = K[v, t, 1, 1] * pc[:, 1] / zc + K[v, t, 1, 2]
            tracks[v, t, :, 0], tracks[v, t, :, 1] = x, y
            centre = -R.T @ tr
            ray = wp - centre
            dist = np.linalg.norm(ray, axis=1)
            d = ray / dist[:, None]
            inside = (z > NEAR) & (x >= -0.5) & (x < width - 0.5) & (y >= -0.5) & (y < height - 0.5)
            facing = dot(wn, -d) > 0
            th, hid = world.first_hit(centre, d, t)
            first = (hid == sid) & (np.abs(th - dist) <= VIS_TOL * dist)
            vis[v, t] = inside & facing & first
    return tracks, vis, pts


# ------------------------------------------------------------ camera model


def expose(rng, radiance, gain, wb, vignette, flicker, read_sigma, shot_k, K):
    """Linear radiance -> 8-bit sRGB-like frame with noise."""
    h, w = radiance.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - K[0, 2]) ** 2 + (yy - K[1, 2]) ** 2) / (0.25 * (w * w + h * h))
    lin = radiance * (gain * flicker) * wb * (1 - vignette * r2)[..., None]
    dn = 255.0 * np.power(np.clip(lin, 0, 1), 1 / 2.2)
    sigma = np.sqrt(read_sigma**2 + shot_k * dn)
    dn = dn + rng.normal(size=dn.shape) * sigma
    return np.clip(np.round(dn), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------- driver


def render_scene(seed, views, frames, height, width, points, photos, ss, moving=None, log=print):
    rng = np.random.default_rng([seed, 0x5CE4E])
    scene_rng = np.random.default_rng(rng.integers(2**63))
    cam_rng = np.random.default_rng(rng.integers(2**63))
    pts_rng = np.random.default_rng(rng.integers(2**63))
    noise_rng = np.random.default_rng(rng.integers(2**63))
    world = World(scene_rng, frames, photos)
    if moving is None:
        moving = bool(cam_rng.random() < 0.5)
    K, E, cams = make_rig(cam_rng, views, frames, height, width, moving)

    # points: 4N candidates, keep those seen at least once, 75/25 objects/floor
    sid, pos, nor = sample_points(pts_rng, world, 4 * points)
    _, vis_c, _ = ground_truth(world, K, E, sid, pos, nor, height, width)
    seen = vis_c.any(axis=(0, 1))
    on_obj = sid >= len(world.planes)
    want_obj = int(round(points * 0.75)) if on_obj.any() else 0
    pick_obj = pts_rng.permutation(np.nonzero(seen & on_obj)[0])[:want_obj]
    pick_gnd = pts_rng.permutation(np.nonzero(seen & ~on_obj)[0])[: points - len(pick_obj)]
    chosen = np.concatenate([pick_obj, pick_gnd])
    if len(chosen) < points:  # top up with points seen nowhere (rare)
        rest = pts_rng.permutation(np.setdiff1d(np.arange(len(sid)), chosen))
        chosen = np.concatenate([chosen, rest[: points - len(chosen)]])
    chosen = pts_rng.permutation(chosen)
    sid, pos, nor = sid[chosen], pos[chosen], nor[chosen]
    tracks, vis, pts3d = ground_truth(world, K, E, sid, pos, nor, height, width)

    queries = np.zeros((views, points, 3))
    unseen = np.zeros((views, points), bool)
    for v in range(views):
        any_vis = vis[v].any(axis=0)
        first = np.argmax(vis[v], axis=0)
        unseen[v] = ~any_vis
        queries[v, :, 0] = np.where(any_vis, first, frames)
        queries[v, :, 1] = np.where(any_vis, tracks[v, first, np.arange(points), 0], 0)
        queries[v, :, 2] = np.where(any_vis, tracks[v, first, np.arange(points), 1], 0)

    video = np.zeros((views, frames, height, width, 3), np.uint8)
    cam_model = []
    for v in range(views):
        gain = noise_rng.uniform(0.85, 1.15)
        wb = noise_rng.uniform(0.96, 1.04, 3)
        vignette = noise_rng.uniform(0.0, 0.3)
        read_sigma = noise_rng.uniform(0.8, 2.5)
        shot_k = noise_rng.uniform(0.01, 0.06)
        cam_model.append(dict(gain=gain, white_balance=wb.tolist(), vignette=vignette, read_sigma=read_sigma, shot_k=shot_k))
        for t in range(frames):
            rad = render_view(world, K[v, t], E[v, t], t, height, width, ss, K[v, t, 0, 0])
            flicker = 1 + noise_rng.normal(0, 0.01)  # auto-exposure jitter
            video[v, t] = expose(noise_rng, rad, gain, wb, vignette, flicker, read_sigma, shot_k, K[v, t])
    info = dict(
        seed=seed,
        renderer="tools/render_scenes.py",
        views=views,
        frames=frames,
        height=height,
        width=width,
        points=points,
        supersample=ss,
        moving_cameras=moving,
        cameras=cams,
        camera_model=cam_model,
        room=world.room,
        sun_direction=world.sun.tolist(),
        ambient=world.ambient.tolist(),
        floor_texture=world.planes[0].texture.name,
        wall_textures=[p.texture.name for p in world.planes[1:]],
        objects=[
            dict(
                shape=b.shape.kind,
                bound=b.shape.bound,
                motion=b.motion,
                texture=b.texture.name,
                texture_size_m=b.texture.size_m,
                specular=b.specular,
                start=b.centres[0].tolist(),
                end=b.centres[-1].tolist(),
            )
            for b in world.bodies
        ],
        points_on_objects=int((sid >= len(world.planes)).sum()),
        points_on_floor=int((sid == 0).sum()),
        visible_fraction=float(vis.mean()),
        occluded_in_frame=int(
            (
                ~vis
                & (tracks[..., 0] >= -0.5)
                & (tracks[..., 0] < width - 0.5)
                & (tracks[..., 1] >= -0.5)
                & (tracks[..., 1] < height - 0.5)
            ).sum()
        ),
        never_seen_per_view=unseen.sum(axis=1).tolist(),
    )
    arrays = dict(
        video=video,
        queries=queries.astype(np.float32),
        intrinsics=K.astype(np.float32),
        extrinsics=E.astype(np.float32),
        gt_tracks=tracks.astype(np.float32),
        gt_visibility=vis,
        gt_points3d=pts3d.astype(np.float32),
        query_unseen=unseen,
    )
    return arrays, info


def write_preview(path, arrays, frames_shown=4, max_points=64):
    """One row per view, `frames_shown` frames across; the first
    `max_points` points drawn filled where visible, hollow where in the
    image but not visible (one colour per point)."""
    video, tracks, vis = arrays["video"], arrays["gt_tracks"], arrays["gt_visibility"]
    V, T, H, W, _ = video.shape
    cols = np.linspace(0, T - 1, frames_shown).round().astype(int)
    canvas = Image.new("RGB", (W * len(cols), H * V))
    rng = np.random.default_rng(7)
    colours = [tuple(int(c) for c in rng.integers(40, 256, 3)) for _ in range(max_points)]
    for v in range(V):
        for j, t in enumerate(cols):
            img = Image.fromarray(video[v, t])
            dr = ImageDraw.Draw(img)
            for p in range(min(max_points, tracks.shape[2])):
                x, y = tracks[v, t, p]
                if not (-0.5 <= x < W - 0.5 and -0.5 <= y < H - 0.5):
                    continue
                box = [x - 3, y - 3, x + 3, y + 3]
                if vis[v, t, p]:
                    dr.ellipse(box, fill=colours[p], outline=(0, 0, 0))
                else:
                    dr.ellipse(box, outline=colours[p])
            canvas.paste(img, (j * W, v * H))
    canvas.save(path)


def parse_size(text):
    try:
        h, w = (int(s) for s in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError("--size expects HxW, e.g. 240x320")
    if h < 8 or w < 8:
        raise argparse.ArgumentTypeError("--size must be at least 8x8")
    return h, w


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--output", help="scene npz (one scene)")
    ap.add_argument("--count", type=int, default=1, help="scenes seed .. seed+count-1 (with --outdir)")
    ap.add_argument("--outdir", help="folder for render_<seed>.npz (with --count)")
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--size", type=parse_size, default=(240, 320), help="HxW")
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--supersample", type=int, default=2, help="S: S x S rays per pixel")
    ap.add_argument("--textures", help="folder of photographs (png/jpg) used as textures")
    ap.add_argument("--moving", choices=["auto", "yes", "no"], default="auto", help="moving rig (auto: half the seeds)")
    ap.add_argument("--preview", help="preview PNG (one scene) or, with --outdir, written per scene")
    a = ap.parse_args(argv)
    if (a.output is None) == (a.outdir is None):
        ap.error("give exactly one of --output and --outdir")
    if a.output and a.count != 1:
        ap.error("--count needs --outdir")
    if min(a.views, a.frames, a.points, a.supersample, a.count) < 1:
        ap.error("--views, --frames, --points, --supersample and --count must be positive")
    photos = []
    if a.textures:
        photos = load_photos(a.textures)
        if not photos:
            ap.error("--textures %s: no png/jpg files" % a.textures)
    else:
        print("no --textures: procedural textures only", file=sys.stderr)
    moving = {"auto": None, "yes": True, "no": False}[a.moving]
    h, w = a.size
    if a.outdir:
        os.makedirs(a.outdir, exist_ok=True)
    for seed in range(a.seed, a.seed + a.count):
        start = time.time()
        arrays, info = render_scene(seed, a.views, a.frames, h, w, a.points, photos, a.supersample, moving)
        info["textures_dir"] = bool(a.textures)
        out = a.output or os.path.join(a.outdir, "render_%04d.npz" % seed)
        np.savez(out, **arrays)
        with open(os.path.splitext(out)[0] + ".json", "w") as f:
            json.dump(info, f, indent=1)
        if a.preview:
            pv = a.preview if a.output else os.path.splitext(out)[0] + "_preview.png"
            write_preview(pv, arrays)
        print(
            "%s: %d objects, visible %.3f, occluded in frame %d, %.1f s"
            % (out, len(info["objects"]), info["visible_fraction"], info["occluded_in_frame"], time.time() - start),
            file=sys.stderr,
        )


if __name__ == "__main__":
    main()
