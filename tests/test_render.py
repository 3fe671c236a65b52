"""Renderer: PNGs and GIFs are written and non-trivial; geometry helpers; bad inputs raise ValueError."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gcpgp_opt.render import box_corners, draw_scene, render_animation, render_frames, render_scenario
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import Trajectory

REPO = Path(__file__).resolve().parents[1]


def test_import_has_no_side_effects() -> None:
    """Importing the renderer imports neither matplotlib nor pyplot (no backend switch at import)."""
    code = "import sys, gcpgp_opt.render; print('matplotlib' in sys.modules, 'matplotlib.pyplot' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert res.stdout.split() == ["False", "False"]


def test_box_corners_analytic() -> None:
    c = box_corners(1.0, 2.0, np.pi / 2, 4.0, 2.0)
    # heading +y: front-left is (-1, +2) from the centre, rear-right (+1, -2)
    np.testing.assert_allclose(c[0], [[0.0, 4.0], [0.0, 0.0], [2.0, 0.0], [2.0, 4.0]], atol=1e-12)


def _png_ok(path: Path) -> np.ndarray:
    assert path.is_file() and path.stat().st_size > 5000
    img = np.asarray(Image.open(path).convert("RGB"))
    assert img.std() > 5.0  # not a blank canvas
    return img


def test_render_scenario_png(small_scenario: Scenario, tmp_path: Path) -> None:
    out = render_scenario(small_scenario, tmp_path / "sub" / "scene.png")
    img = _png_ok(out)
    assert img.shape[:2] == (800, 800)


def test_render_with_plans_candidates_and_executed(small_scenario: Scenario, tmp_path: Path) -> None:
    s = small_scenario
    t = np.arange(0, 4.01, 0.5)
    plan = Trajectory.from_xy(t, np.stack([10 + 8 * t, 0.2 * t], -1), 0.0, 8.0)
    cands = np.stack([np.stack([10 + 8 * t, o + 0 * t], -1) for o in (-1.0, 0.0, 1.0)])
    exe = np.stack([s.ego.x[:25], s.ego.y[:25]], -1)
    plain = _png_ok(render_scenario(s, tmp_path / "a.png", k=24, view_radius=30.0))
    drawn = _png_ok(
        render_scenario(
            s,
            tmp_path / "b.png",
            k=24,
            plans=[plan, cands],
            executed=exe,
            ego_states=s.ego.slice(slice(0, 25)),
            view_radius=30.0,
        )
    )
    assert np.abs(plain.astype(int) - drawn.astype(int)).sum() > 0  # the extra layers changed pixels


def test_draw_scene_rejects_bad_inputs(small_scenario: Scenario, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="time index"):
        render_scenario(small_scenario, tmp_path / "x.png", k=small_scenario.num_steps)
    with pytest.raises(ValueError, match="plan"):
        render_scenario(small_scenario, tmp_path / "x.png", plans=[np.zeros((3, 3))])


def test_draw_scene_whole_map_limits(small_scenario: Scenario) -> None:
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    draw_scene(ax, small_scenario, view_radius=None)
    xmin, ymin, xmax, ymax = small_scenario.map.bounds
    assert ax.get_xlim()[0] <= xmin and ax.get_xlim()[1] >= xmax
    assert ax.get_ylim()[0] <= ymin and ax.get_ylim()[1] >= ymax


def test_render_animation_gif(small_scenario: Scenario, tmp_path: Path) -> None:
    s = small_scenario
    k0 = s.num_history
    n = 6
    poses = np.stack([s.ego.x, s.ego.y, s.ego.heading], -1)[k0 : k0 + n]
    boxes = [np.array([[30.0 + i, 3.5, 0.0, 4.5, 1.9, 0.0], [90.0, -1.0, 0.0, 0.5, 0.5, 3.0]]) for i in range(n)]
    plans = [poses[i:, :2] if i < n - 1 else None for i in range(n)]
    out = render_animation(s, tmp_path / "run.gif", poses, agent_boxes=boxes, plans_xy=plans, fps=5)
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == n
        assert im.info["duration"] == 200
    # default agents from the scenario, no plans
    out2 = render_animation(s, tmp_path / "run2.gif", poses[:3])
    with Image.open(out2) as im:
        assert im.n_frames == 3


def test_render_animation_rejects_bad_inputs(small_scenario: Scenario, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="ego_poses"):
        render_animation(small_scenario, tmp_path / "a.gif", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="one entry per ego pose"):
        render_animation(small_scenario, tmp_path / "a.gif", np.zeros((4, 3)), plans_xy=[None])
    with pytest.raises(ValueError, match="at least one frame"):
        render_frames(tmp_path / "a.gif", 0, lambda ax, i: [])
