"""Toolpath playback viewer (``stiffopt view OUT`` on a ``stiffopt path --out OUT`` folder)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stiffopt.cli import main


@pytest.fixture(scope="module")
def path_dir(tmp_path_factory):
    from test_path import milling_dict

    from stiffopt.path import path_file_from_dict, plan_path, toolpath_from_setup
    from stiffopt.path.export import write_path_outputs

    d = milling_dict(n=5)
    pf = path_file_from_dict(d)
    tp = toolpath_from_setup(pf.build())
    res = plan_path(tp, samples=6, refine_iters=2)
    out = tmp_path_factory.mktemp("path")
    write_path_outputs(out, tp, res, robot_spec=pf.spec.robot.model_dump(mode="json"), figures=False)
    return out, tp, res


@pytest.fixture()
def viewer(path_dir):
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.path_app import PathViewer, check_path_dir

    server, _ = start_server("127.0.0.1", 0, echo=None)
    try:
        yield PathViewer(server, check_path_dir(path_dir[0]))
    finally:
        server.stop()


def test_nodes_and_playback(viewer, path_dir):
    _, tp, res = path_dir
    names = set(viewer.node_names())
    assert {"/grid", "/path/segments", "/path/axes", "/selected"} <= names
    assert any(n.startswith("/robot/path/iiwa_link_") for n in names)
    assert set(names) <= set(viewer.server.scene._handle_from_node_name)
    viewer.show(3)
    assert viewer.index == 3 and int(viewer.slider.value) == 3
    np.testing.assert_allclose(viewer.nodes["/selected"].position, tp.T[3, :3, 3], atol=1e-12)
    assert "waypoint 3" in viewer.info.content
    viewer.show(0)
    viewer.speed.value = 1e4
    viewer.play(block=True)
    assert viewer.index == tp.W - 1
    with pytest.raises(Exception, match="out of range"):
        viewer.show(tp.W)


def test_cli_view_path_dir(path_dir, capsys):
    assert main(["view", str(path_dir[0]), "--port", "0", "--no-browser", "--exit-after-start"]) == 0
    assert "stiffopt path viewer for" in capsys.readouterr().out


def test_cli_view_damaged_path_result(tmp_path, capsys):
    (tmp_path / "path_result.json").write_text(json.dumps({"result": {"q": [[0.0] * 7]}}))
    assert main(["view", str(tmp_path), "--port", "0", "--no-browser", "--exit-after-start"]) == 2
    err = capsys.readouterr().err
    assert "damaged path result" in err and err.count("\n") == 1
