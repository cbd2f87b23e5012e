"""Shared fixtures: small synthetic videos and image folders written in tmp_path."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import av
import cv2
import numpy as np
import pytest

from tests.synthetic import texture

os.environ.setdefault("TERMINAL_WIDTH", "200")

ROOT = Path(__file__).resolve().parents[1]
"""The project's root folder (tests never depend on the working folder)."""
REALDATA = ROOT.parent / "shared" / "realdata"
"""The real clips and logs, ``../shared/realdata`` beside the project (tests skip without)."""


def load_script(path: Path, name: str) -> ModuleType:
    """Import a script (a benchmark, make_golden.py) as the module ``name``, registered in
    ``sys.modules`` (its dataclasses need it)."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--slow``: the fuzz tests run randomised and much longer (run it before a release)."""
    parser.addoption(
        "--slow",
        action="store_true",
        default=False,
        help="randomised, longer fuzzing (tests/test_fuzz.py); CI runs it derandomised",
    )


def pytest_configure(config: pytest.Config) -> None:
    """Tell the fuzz tests, which read it at import, whether ``--slow`` was given."""
    if config.getoption("--slow"):
        os.environ["VPCLI_FUZZ_SLOW"] = "1"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the tests marked ``realdata`` when ``../shared/realdata`` is absent."""
    del config
    if REALDATA.is_dir():
        return
    skip = pytest.mark.skip(reason=f"no real data at {REALDATA}")
    for item in items:
        if "realdata" in item.keywords:
            item.add_marker(skip)


os.environ.setdefault("TYPER_USE_RICH", "0")


def drive_frames(n: int, *, width: int = 320, height: int = 240, seed: int = 0) -> list[np.ndarray]:
    """Frames of a textured floor moving down the image, with a textured box on the left."""
    tex = texture(height * 3, width * 2, seed=seed)
    box = texture(height, width, seed=seed + 1)
    frames = []
    for i in range(n):
        shift = np.array([[1, 0, width // 2], [0, 1, height * 2 - 3 * i], [0, 0, 1]], float)
        img = cv2.warpPerspective(tex, shift, (width, height), flags=cv2.WARP_INVERSE_MAP)
        img[height // 8 : height * 7 // 8, : width // 4] = box[
            height // 8 : height * 7 // 8, : width // 4
        ]
        frames.append(img)
    return frames


def write_video(
    path: Path, frames: list[np.ndarray], *, fps: int = 10, faststart: bool = False
) -> Path:
    """Write gray frames as an H.264 mp4 with PyAV (index at the front with ``faststart``)."""
    options = {"movflags": "faststart"} if faststart else {}
    with av.open(str(path), "w", options=options) as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.height, stream.width = frames[0].shape
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": "18"}
        for img in frames:
            frame = av.VideoFrame.from_ndarray(cv2.cvtColor(img, cv2.COLOR_GRAY2RGB), "rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


@pytest.fixture(scope="session")
def drive_video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12-frame synthetic drive video with an obstacle on the left."""
    return write_video(tmp_path_factory.mktemp("video") / "drive.mp4", drive_frames(12))


@pytest.fixture
def image_folder(tmp_path: Path) -> Path:
    """A folder of 8 PNG frames named so that natural order matters."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, img in enumerate(drive_frames(8)):
        cv2.imwrite(str(folder / f"frame{i}.png"), img)
    return folder
