"""Real-browser check of the saved pages: headless Chromium (Debian's package, installed by
scripts/install-browser.sh) renders scene.html and report.html; the screenshots must show
the robot and the organ in the estimate's colormap."""
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def chromium():
    r = subprocess.run(["sh", str(ROOT / "scripts" / "install-browser.sh")], capture_output=True, text=True)
    if r.returncode != 0 or not Path(CHROMIUM).exists():
        pytest.skip(f"chromium not available: {r.stderr.strip()[-300:]}")
    return CHROMIUM


def screenshot(browser: str, page: Path, out: Path, tmp: Path) -> np.ndarray:
    """(768, 1024, 3) float RGB in [0, 1] of `page` rendered by headless Chromium."""
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp / 'profile'}", f"--screenshot={out}", "--window-size=1024,768",
           "--virtual-time-budget=5000", page.resolve().as_uri()]
    subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   timeout=120, check=False)  # pipes would be held open by chromium's helpers
    assert out.is_file(), f"chromium wrote no screenshot for {page}"
    import matplotlib.image as mpimg
    img = mpimg.imread(out)[..., :3].astype(float)
    assert img.shape == (768, 1024, 3)
    return img


def hsv(img: np.ndarray) -> np.ndarray:
    import matplotlib.colors as mc
    return mc.rgb_to_hsv(np.clip(img, 0, 1))


def viridis_fraction(img: np.ndarray, lo: float, hi: float) -> float:
    """Fraction of saturated pixels whose hue (degrees) lies in [lo, hi]: viridis runs from
    purple (~285) through blue-green (~180) to yellow (~55); lighting keeps the hue."""
    h = hsv(img)
    deg = h[..., 0] * 360
    return float(np.mean((h[..., 1] > 0.45) & (h[..., 2] > 0.15) & (deg >= lo) & (deg <= hi)))


def test_viridis_hue_bands_are_what_the_check_assumes():
    import matplotlib
    rgb = np.asarray(matplotlib.colormaps["viridis"](np.array([0.0, 0.05, 0.5, 1.0])))[:, :3]
    deg = hsv(rgb[None])[0, :, 0] * 360
    assert 270 <= deg[0] <= 300 and 270 <= deg[1] <= 300      # the low end: purple
    assert 160 <= deg[2] <= 200 and 40 <= deg[3] <= 70         # teal, yellow


def test_scene_page_shows_robot_and_coloured_organ(chromium, ur5_run, tmp_path):
    from palpation.app.viewer import write_scene_html
    d = ur5_run.run_dir
    img = screenshot(chromium, d / "scene.html", tmp_path / "scene.png", tmp_path)
    # not blank: many distinct colours, real contrast
    assert img.std() > 0.05
    assert len(np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 200
    # the organ in viridis: its purple low end and its teal/green/yellow high end
    assert viridis_fraction(img, 265, 305) > 0.01
    assert viridis_fraction(img, 60, 200) > 0.0005
    # the robot: the same scene without it differs in a large part of the picture
    bare = write_scene_html(d, out=tmp_path / "bare.html", show_robot=False)
    img0 = screenshot(chromium, bare, tmp_path / "bare.png", tmp_path)
    changed = np.mean(np.abs(img - img0).max(axis=2) > 0.1)
    assert changed > 0.03, f"robot covers only {changed:.3%} of the picture"
    # ... and the organ stays where it was (the viridis pixels are there without the robot too)
    assert viridis_fraction(img0, 265, 305) > 0.01


def test_report_page_shows_the_figure(chromium, ur5_run, tmp_path):
    img = screenshot(chromium, ur5_run.run_dir / "report.html", tmp_path / "report.png", tmp_path)
    assert img.std() > 0.05
    white = np.mean(img.min(axis=2) > 0.95)
    assert 0.2 < white < 0.98                      # a page with content on a white background
    assert viridis_fraction(img, 265, 305) > 0.01  # the stiffness maps (viridis) are drawn
    # the same colours as the PNG figure itself
    import matplotlib.image as mpimg
    fig = mpimg.imread(ur5_run.run_dir / "stiffness_map.png")[..., :3]
    assert viridis_fraction(fig, 265, 305) > 0.05
