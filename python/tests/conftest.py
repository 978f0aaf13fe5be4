"""Shared helpers: the repository, the `mvtap` CLI binary, synthetic clips."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = REPO / "fixtures"


def cli_binary() -> pathlib.Path:
    """target/release/mvtap, built when missing (CARGO_TARGET_DIR honoured)."""
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    exe = target / "release" / "mvtap"
    if not exe.exists():
        subprocess.run(
            ["cargo", "build", "--release", "--bin", "mvtap"], cwd=REPO, check=True
        )
    return exe


@pytest.fixture(scope="session")
def mvtap_cli():
    exe = cli_binary()

    def run(*args, cwd=None):
        out = subprocess.run(
            [str(exe), *map(str, args)], cwd=cwd, capture_output=True, text=True
        )
        assert out.returncode == 0, f"mvtap {args}: {out.stderr}"
        return out

    return run


@pytest.fixture(scope="session")
def synth_scene(mvtap_cli, tmp_path_factory):
    """A small synthetic scene npz (2 views with cameras), made by `mvtap synth`."""
    path = tmp_path_factory.mktemp("synth") / "scene.npz"
    mvtap_cli(
        "synth", "--seed", "7", "--views", "2", "--frames", "12", "--size", "96x128",
        "--points", "16", "--supersample", "1", "--output", path,
    )
    return path


def load_scene(path):
    with np.load(path) as z:
        return {k: z[k] for k in ("video", "queries", "intrinsics", "extrinsics")}


def tiny_case():
    case = FIXTURES / "mvtap_tiny"
    meta = json.loads((case / "case.json").read_text())
    with np.load(case / "expected.npz") as z:
        expected = {k: z[k] for k in ("tracks", "visibility", "confidence")}
    return case, meta, load_scene(case / "input.npz"), expected
