"""The explorer session without a browser: headless side view, recordings, physics blow-ups, start-up errors.

The policy is a freshly initialised UniversalActor saved with `save_checkpoint` (no trained run is needed): it goes
through the same `load_policy` path a trained run does.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
import torch

from apps.explorer import cli
from apps.explorer.app import AppConfig, ExplorerApp
from apps.explorer.runs import load_runs
from apps.explorer.untrained import write_untrained_run
from legged_cmorl.checkpoint import load_checkpoint, save_checkpoint

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_untrained_run(tmp_path_factory.mktemp("explorer") / "untrained", output_gain=20.0)


@pytest.fixture(scope="module")
def other_run(tmp_path_factory):
    return write_untrained_run(tmp_path_factory.mktemp("explorer") / "other", seed=1, output_gain=20.0)


@pytest.fixture(scope="module")
def app(run_dir, other_run):
    app = ExplorerApp(load_runs([str(run_dir), str(other_run)]),
                      AppConfig(port=0, lanes=1, record_seconds=4.0)).start()
    deadline = time.time() + 30
    while (app.sim.sim_time < 2.2 or app.frame_version < 2) and time.time() < deadline:
        time.sleep(0.1)
    yield app
    app.stop()


def _wait(predicate, timeout=15.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_image_panel_shows_the_robot(app):
    frame = app.last_frame
    assert frame is not None and frame.shape == (480, 640, 3)
    assert frame is app.gui_image.image  # what the panel holds is the frame just rendered
    assert frame.std() > 10  # not blank
    # The same view with the robot sunk under the floor: every pixel that differs belongs to the robot.
    qpos = app.sim.qpos()
    sunk = qpos.copy()
    sunk[:, 2] -= 50.0
    with_robot = app.render_thread.render(app.sim.model, qpos, app.scene.lane_offsets).result()
    without = app.render_thread.render(app.sim.model, sunk, app.scene.lane_offsets).result()
    robot = np.abs(with_robot.astype(int) - without.astype(int)).max(axis=2) > 25
    assert 0.005 < robot.mean() < 0.5, robot.mean()
    rows, cols = np.nonzero(robot)
    # The camera looks at the robot: its pixels sit around the picture's centre.
    assert abs(cols.mean() - 320) < 120 and abs(rows.mean() - 240) < 140
    ARTIFACTS.mkdir(exist_ok=True)
    imageio.imwrite(ARTIFACTS / "explorer_side_view.png", with_robot)


def test_recording_writes_playable_videos_with_the_right_frame_count(app, tmp_path):
    assert _wait(lambda: app.sim.sim_time > 2.2)
    app.paused = True  # hold the buffer still so the video can be compared with its states
    time.sleep(0.2)
    try:
        mp4 = app.record(1.0, "mp4", tmp_path / "clip.mp4")
        reader = imageio.get_reader(mp4)
        frames = [f for f in reader]
        assert len(frames) == app.buffer.fps
        assert frames[0].shape == (480, 640, 3)
        assert reader.get_meta_data()["fps"] == pytest.approx(app.buffer.fps)
        # The video shows the buffered states: each frame is (up to H.264 loss) a direct render of its state.
        states = app.buffer.last(1.0)
        for k in (0, len(states) - 1):
            direct = app.render_thread.render(app.sim.model, states[k], app.scene.lane_offsets).result()
            assert np.abs(frames[k].astype(int) - direct.astype(int)).mean() < 4.0
        gif = app.record(0.5, "gif", tmp_path / "clip.gif")
    finally:
        app.paused = False
    # A GIF merges identical consecutive frames into one longer frame, so check the duration, not the count.
    from PIL import Image

    with Image.open(gif) as im:
        total_ms = sum((im.seek(i), im.info["duration"])[1] for i in range(im.n_frames))
        size = im.size
    assert total_ms == pytest.approx(500, abs=10)
    assert size == (320, 240)
    with pytest.raises(ValueError, match="expected a name ending in .mp4 or .gif"):
        app.record(1.0, "mp4", tmp_path / "clip.avi")


def test_preference_change_reaches_the_policy(app):
    obs = app.sim.obs[0].copy()
    before = app.sim.action_for(obs, app.sim.preferences[0])
    app._set_w(np.array([0.9, 0.1]))
    np.testing.assert_allclose(app.sim.preferences[0], [0.9, 0.1])
    assert app.gui_tradeoff.value == pytest.approx(0.1)
    after = app.sim.action_for(obs, app.sim.preferences[0])
    assert np.abs(after - before).max() > 1e-3


def test_physics_blow_up_resets_the_robot_and_says_so(app, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to ./MUJOCO_LOG.TXT
    t0 = app.sim.sim_time
    with app.sim.lock:
        qpos, qvel = app.sim.env.qpos.copy(), app.sim.env.qvel.copy()
        qvel[0, :] = 1e9
        app.sim.env.set_state(qpos, qvel)
    assert _wait(lambda: any("physics blew up" in e for e in app.sim.events)), list(app.sim.events)
    assert _wait(lambda: "physics blew up" in app.gui_status.content)
    assert _wait(lambda: app.sim.sim_time > t0 + 0.5)  # the loop goes on
    assert np.all(np.isfinite(app.sim.env.qvel)) and np.abs(app.sim.env.qvel).max() < 100
    assert app.loop_error is None


# ---------------------------------------------------------------- start-up errors
def _main(capsys, *argv):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    rc = cli.main(parser.parse_args(list(argv)))
    return rc, capsys.readouterr().err


def test_binds_loopback_unless_asked(app):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    assert parser.parse_args([]).host == "127.0.0.1"
    assert AppConfig().host == "127.0.0.1"
    assert app.url.startswith("http://127.0.0.1:")
    import socket

    with socket.create_connection(("127.0.0.1", app.server.get_port()), timeout=5):
        pass  # and it is listening there


def test_startup_errors_name_the_problem(capsys, tmp_path, run_dir):
    rc, err = _main(capsys, str(tmp_path / "missing"))
    assert rc == 2 and "no such run folder or checkpoint file" in err
    with pytest.raises(SystemExit):
        _main(capsys, str(run_dir), "--record-seconds", "0")
    assert "argument --record-seconds: expected a finite number in (0.0, inf]" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    rc, err = _main(capsys, str(tmp_path / "empty"))
    assert rc == 2 and "not a run folder" in err
    corrupt = tmp_path / "corrupt" / "checkpoints"
    corrupt.mkdir(parents=True)
    (corrupt / "latest.pt").write_bytes(b"\x00garbage")
    rc, err = _main(capsys, str(tmp_path / "corrupt"))
    assert rc == 2 and "not a readable checkpoint" in err
    rc, err = _main(capsys, str(run_dir), "--task", "biped")
    assert rc == 2 and "task: expected 'biped'" in err
    payload = load_checkpoint(run_dir)
    payload.pop("_path")
    payload["task"] = "hexapod"
    save_checkpoint(tmp_path / "other" / "checkpoints" / "latest.pt", payload)
    rc, err = _main(capsys, str(tmp_path / "other"))
    assert rc == 2 and "task: expected one of" in err and "'hexapod'" in err
    bad_front = tmp_path / "badfront"
    save_checkpoint(bad_front / "checkpoints" / "latest.pt", {**payload, "task": "quadruped"})
    (bad_front / "eval").mkdir()
    (bad_front / "eval" / "front.json").write_text("[1, 2")
    rc, err = _main(capsys, str(bad_front))
    assert rc == 2 and "front.json: not a readable JSON front" in err
    biped = write_untrained_run(tmp_path / "biped", task="biped")
    rc, err = _main(capsys, str(run_dir), str(biped))
    assert rc == 2 and "explore runs of one task at a time" in err


def test_an_address_it_cannot_serve_on_is_one_line_and_exit_2(capsys, run_dir):
    import socket

    start = time.time()
    rc, err = _main(capsys, str(run_dir), "--host", "203.0.113.7", "--port", "0")  # TEST-NET: not this machine
    assert rc == 2 and err.strip().count("\n") == 0 and "cannot serve on 203.0.113.7:0" in err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        rc, err = _main(capsys, str(run_dir), "--port", str(port))
    assert rc == 2 and f"cannot serve on 127.0.0.1:{port}" in err and "in use" in err
    assert time.time() - start < 30  # no hang, no retrying of other ports


def test_no_run_dir_and_nothing_shipped_is_a_clear_error(capsys, monkeypatch, tmp_path):
    monkeypatch.setattr("legged_cmorl.policy.SHIPPED_POLICIES_DIR", tmp_path)  # a package with no policy shipped
    rc, err = _main(capsys)
    assert rc == 2 and "no shipped policy for task 'quadruped'" in err


def test_untrained_checkpoint_is_a_real_checkpoint(run_dir):
    payload = load_checkpoint(run_dir)
    assert payload["algo"] == "untrained" and payload["iteration"] == 0
    assert isinstance(payload["actor"]["mean_net.0.weight"], torch.Tensor)


def test_pause_and_single_steps(app):
    app.paused = True
    time.sleep(0.2)
    t0, steps = app.sim.sim_time, app.sim.steps
    time.sleep(0.3)
    assert app.sim.steps == steps  # paused means paused
    for _ in range(3):
        app._request_step()
    assert _wait(lambda: app.sim.steps == steps + 3)
    time.sleep(0.2)
    assert app.sim.steps == steps + 3
    assert app.sim.sim_time == pytest.approx(t0 + 3 * app.sim.control_dt)
    app.paused = False
    assert _wait(lambda: app.sim.steps > steps + 10)


def test_robots_side_by_side_and_switching_runs(app, other_run):
    app._set_w(np.array([0.25, 0.75]))
    app._request_rebuild(0, 3)
    assert _wait(lambda: app.sim.lanes == 3 and len(app.scene.lanes) == 3 and app.sim.steps > 5)
    np.testing.assert_allclose(app.sim.preferences[0], [0.25, 0.75])  # robot 1 keeps its preference
    assert app.sim.qpos().shape[0] == 3
    assert app.gui_lane.options == ("robot 1", "robot 2", "robot 3")
    version = app.frame_version
    assert _wait(lambda: app.frame_version >= version + 2)
    assert app.last_frame.shape == (480, 640, 3)
    app._request_rebuild(1, 1)  # the second loaded run
    assert _wait(lambda: app.run.path == other_run and app.sim.lanes == 1 and app.sim.steps > 5)
    assert app.sim.policy is app.runs[1].policy
    assert "other" in app.gui_run_info.content
    app._request_rebuild(0, 1)
    assert _wait(lambda: app.run_index == 0 and app.sim.steps > 5)


def test_three_objectives_get_one_slider_each_kept_on_the_simplex(tmp_path):
    run = write_untrained_run(tmp_path / "three", output_gain=20.0,
                              objectives=["velocity_tracking", "energy_efficiency", "smoothness"])
    (run / "eval").mkdir()
    corners = np.eye(3).tolist() + [[1 / 3] * 3]
    (run / "eval" / "front.json").write_text(json.dumps({
        "task": "quadruped", "objective_names": ["velocity_tracking", "energy_efficiency", "smoothness"],
        "constraint_names": ["foot_contact", "balance", "height"], "thresholds": [0.4, 0.025, 0.025],
        "objective_bounds": {"min": [0] * 3, "max": [1] * 3}, "metrics": {},
        "points": [{"preference": w, "objectives": [0.2 + 0.6 * x for x in w[::-1]], "costs": [0.0] * 3,
                    "feasible": True, "on_front": True} for w in corners]}))
    app = ExplorerApp(load_runs([str(run)]), AppConfig(port=0, lanes=2))
    try:
        before = app.gui_front_image.image.copy()
        app.gui_front_x.value = "smoothness"  # plot smoothness against energy_efficiency instead
        assert app.front_axes == (2, 1)
        after = app.gui_front_image.image
        assert before.shape != after.shape or np.abs(before.astype(int) - after.astype(int)).max() > 0
        assert len(app.gui_weights) == 3
        assert [s.value for s in app.gui_weights] == pytest.approx([1 / 3] * 3, abs=1e-3)
        w = app.move_weight(2, 0.5)
        np.testing.assert_allclose(w, [0.25, 0.25, 0.5])
        assert [s.value for s in app.gui_weights] == pytest.approx([0.25, 0.25, 0.5])
        assert app.gui_tradeoff.value == pytest.approx(0.75)  # the trade-off slider is shown for N = 3 too
        w = app.move_weight(0, 1.0)
        np.testing.assert_allclose(w, [1.0, 0.0, 0.0])
        np.testing.assert_allclose(app.move_weight(0, 0.4), [0.4, 0.3, 0.3])  # from a corner: shared equally
        np.testing.assert_allclose(app.sim.preferences[1], [1.0, 0.0, 0.0])  # robot 2 untouched
        assert "w = (0.40, 0.30, 0.30)" in app.gui_w.content
        obs = app.sim.obs[0]
        assert np.abs(app.sim.action_for(obs, [0.4, 0.3, 0.3]) - app.sim.action_for(obs, [0, 0, 1])).max() > 1e-3
    finally:
        app.stop()
