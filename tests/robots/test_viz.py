"""Meshcat helpers: the offline recorder produces a self-contained page holding the robot, organ and path."""
import base64
import re

import numpy as np
import pytest
import umsgpack

from robots.errors import RobotError
from robots.load import load_robot
from robots.scene import Scene
from robots.viz import colormap, recorder, save_html, scene_html, set_robot_configuration, show_path, \
    show_robot, show_scene

DATA_URI = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


def decoded_commands(html):
    return [umsgpack.unpackb(base64.b64decode(m)) for m in DATA_URI.findall(html)]


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_saved_html_is_self_contained_and_holds_robot_organ_path(tmp_path, ur5):
    scene = Scene.default(ur5, curved=True)
    vis = recorder()
    stiffness = lambda uv: 1000.0 + 5000.0 * np.exp(-np.sum((uv - 0.04) ** 2, axis=1) / 1e-4)   # noqa: E731
    show_scene(vis, scene, stiffness)
    show_robot(vis, ur5, ur5.q_home)
    uv = np.column_stack([np.linspace(0.01, 0.07, 20), np.full(20, 0.04)])
    show_path(vis, scene.surface.point(uv))
    out = save_html(vis, tmp_path / "run" / "scene.html")
    html = out.read_text()
    assert out.is_file() and len(html) > 100_000                       # the viewer JS is inline
    assert not re.search(r"<script[^>]+src\s*=", html)                  # no external scripts at all
    assert not re.search(r"""(src|href)\s*=\s*["']https?://""", html)
    assert "MeshCat.Viewer" in html
    cmds = decoded_commands(html)
    paths = {c["path"] for c in cmds}
    assert "/meshcat/scene/organ" in paths
    assert "/meshcat/scene/obstacles/table/shape" in paths
    assert "/meshcat/paths/path" in paths
    for g in ur5.visual_model.geometryObjects:
        assert f"/meshcat/robot/{g.name}" in paths                      # placed by a set_transform
    organ = next(c for c in cmds if c["path"] == "/meshcat/scene/organ")
    attrs = organ["object"]["geometries"][0]["data"]["attributes"]
    assert "color" in attrs and "position" in attrs


def test_robot_transforms_follow_fk(ur5):
    vis = recorder()
    q = ur5.q_home + 0.1
    show_robot(vis, ur5, q)
    cmds = decoded_commands(vis.static_html())
    tf = {c["path"]: c for c in cmds if c["type"] == "set_transform"}
    # the tip sphere's node transform (its joint frame) times its placement is the tip pose
    k = ur5.visual_model.getGeometryId("tip_sphere")
    g = ur5.visual_model.geometryObjects[k]
    M_joint = np.array(tf["/meshcat/robot/tip_sphere"]["matrix"]).reshape(4, 4).T     # column-major
    M_shape = np.array(tf["/meshcat/robot/tip_sphere/shape"]["matrix"]).reshape(4, 4).T
    np.testing.assert_allclose((M_joint @ M_shape)[:3, 3], ur5.fk(q)[:3, 3], atol=1e-6)
    np.testing.assert_allclose(M_shape, g.placement.homogeneous, atol=1e-6)
    # moving the robot only rewrites transforms
    set_robot_configuration(vis, ur5, ur5.q_home)
    tf2 = {c["path"]: c for c in decoded_commands(vis.static_html()) if c["type"] == "set_transform"}
    M2 = np.array(tf2["/meshcat/robot/tip_sphere"]["matrix"]).reshape(4, 4).T
    np.testing.assert_allclose((M2 @ M_shape)[:3, 3], ur5.fk(ur5.q_home)[:3, 3], atol=1e-6)


def test_dvrk_scene_html_one_call(tmp_path):
    psm = load_robot("dvrk_psm")
    scene = Scene.default(psm)
    html = scene_html(psm, scene, out=tmp_path / "psm.html")
    paths = {c["path"] for c in decoded_commands(html)}
    assert "/meshcat/robot/shaft" in paths and "/meshcat/scene/obstacles/other_instrument/shape/body" in paths
    assert (tmp_path / "psm.html").read_text() == html


def test_colormap_and_bad_inputs(ur5):
    c = colormap(np.array([0.0, 0.5, 1.0]))
    assert c.shape == (3, 3) and np.all((c >= 0) & (c <= 1)) and not np.allclose(c[0], c[2])
    vis = recorder()
    with pytest.raises(RobotError, match="one per chart vertex"):
        show_scene(vis, Scene.default(ur5), np.zeros(5))
    with pytest.raises(RobotError, match="path points"):
        show_path(vis, np.array([[0.0, 0.0, np.nan], [1.0, 0, 0]]))


def test_ur5_mesh_visuals_embed_the_stl_links():
    from robots.ur5 import load_ur5
    r = load_ur5(mesh_visuals=True)
    vis = recorder()
    show_robot(vis, r, r.q_home)
    cmds = decoded_commands(vis.static_html())
    meshes = [c for c in cmds if c["type"] == "set_object" and "_link_0" in c["path"]]
    assert len(meshes) >= 6
    assert any(c["object"]["geometries"][0].get("format") == "stl" for c in meshes)
    # collision geometry stays primitive
    assert all(g.meshPath == "" or g.name.startswith("ft") for g in r.collision_model.geometryObjects)
