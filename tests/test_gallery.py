"""experiments/gallery.py at toy sizes: every README picture is still made by the pipeline.

One run of ``python experiments/gallery.py --tiny`` (a subprocess: the script sets its own JAX
settings) into a temporary folder; each picture is then checked for being there, of the size
asked for and not blank. The OVITO render needs Vulkan and the Blender render a Python with
``bpy`` (``JAXSPH_BPY_PYTHON``) or ``blender`` on PATH: where the gallery skipped them, their
tests skip with the reason it printed.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import once_for_all_workers

# 50 s of setup: the whole gallery script at toy sizes, every part of which (run, render,
# plot, export, surface, OVITO, Blender) is tested on its own in the default suite.
pytestmark = pytest.mark.heavy

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "gallery.py"
FILES = ("waterwheel_2d.gif", "waterwheel_2d_wheel.png", "waterwheel_3d_ovito.png",
         "waterwheel_3d_blender.png", "viscosity_study.png", "river_wheel.gif",
         "floating_box.gif", "floating_box_3d.png")
TINY_RESOLUTION = (96, 54)  # gallery.SIZES["tiny"]["resolution"]: the OVITO and Blender renders


def run_gallery(out: Path) -> None:
    proc = subprocess.run([sys.executable, str(SCRIPT), "--tiny", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=out,
                          env=dict(os.environ, JAX_PLATFORMS="cpu"))
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    (out / "stdout.txt").write_text(proc.stdout)


@pytest.fixture(scope="module")
def gallery(tmp_path_factory):
    out = once_for_all_workers(tmp_path_factory, "gallery", run_gallery)
    stdout = (out / "stdout.txt").read_text()
    skipped = dict(re.findall(r"^skipped (\S+): (.*)$", stdout, re.M))
    return out, stdout, skipped


def picture(gallery, name):
    out, _, skipped = gallery
    path = out / name
    if name in skipped:
        assert not path.exists()
        pytest.skip(f"the gallery skipped {name}: {skipped[name]}")
    assert path.is_file(), f"{name} was neither written nor reported as skipped"
    assert 2_000 < path.stat().st_size < 2_000_000, path.stat().st_size
    from PIL import Image

    return Image.open(path)


def not_blank(image):
    rgb = np.asarray(image.convert("RGB"), float)
    assert np.ptp(rgb) > 50 and len(np.unique(rgb.reshape(-1, 3), axis=0)) > 8
    return rgb


def test_reports_times_and_every_file(gallery):
    out, stdout, skipped = gallery
    assert re.search(r"^\s+total\s+[\d.]+ s$", stdout, re.M), stdout[-2000:]
    for name in FILES:  # each listed with its size, or with why it was skipped
        assert re.search(rf"^\s+{re.escape(name)}\s+(\d+ kB|skipped: .+)$", stdout, re.M), name
    assert set(skipped) <= {"waterwheel_3d_ovito.png", "waterwheel_3d_blender.png"}, skipped


@pytest.mark.parametrize("name", ["waterwheel_2d.gif", "river_wheel.gif", "floating_box.gif"])
def test_gif_has_frames_of_the_run(gallery, name):
    gif = picture(gallery, name)
    assert gif.format == "GIF" and gif.n_frames >= 4
    assert 150 < gif.size[0] < 400 and gif.size[0] > gif.size[1]  # 7 inches at 40 dpi
    first = not_blank(gif)
    gif.seek(gif.n_frames - 1)
    assert np.abs(not_blank(gif) - first).max() > 50  # the fluid moved


@pytest.mark.parametrize("name", ["waterwheel_2d_wheel.png", "viscosity_study.png"])
def test_plots(gallery, name):
    image = picture(gallery, name)
    assert image.format == "PNG" and min(image.size) > 300
    not_blank(image)


@pytest.mark.parametrize("name", ["waterwheel_3d_ovito.png", "waterwheel_3d_blender.png"])
def test_renders(gallery, name):
    image = picture(gallery, name)
    assert image.format == "PNG" and image.size == TINY_RESOLUTION
    not_blank(image)
