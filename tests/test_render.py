"""`salctl render`: filmed episodes show the scene and move, tiles make a grid with labels, a
GIF (and an MP4) reads back, a run's video acts as its evaluation did, and every bad input is
one line."""

from __future__ import annotations

import json
import sys
import zlib

import numpy as np
import pytest

from salctl import render as R
from salctl.errors import SalctlError

# MuJoCo fixes its OpenGL backend when it is first imported: choose a headless one now, while
# the test session is collected and before any test imports MuJoCo.
try:
    GL = R.headless_gl()
    NO_GL = None
except SalctlError as e:
    GL, NO_GL = None, str(e)

needs_gl = pytest.mark.skipif(NO_GL is not None, reason=f"no headless OpenGL: {NO_GL}")
SMALL = (96, 72)


def film(domain: str, task: str, steps: int, size=SMALL, every: int = 1) -> R.Track:
    """``steps`` steps of the task's scripted solver, filmed."""
    from salctl.envs import make_env, scripted_policy
    from salctl.envs.scripted import run_episode

    track = R.Track(f"{domain}/{task}", size[0], size[1], 1)
    rec = R.Recorder(make_env(domain, task, seed=0, max_episode_steps=steps), domain, track,
                     every, steps)
    try:
        run_episode(rec, scripted_policy(domain, task).get_action, 0)
    finally:
        rec.close()
    return track


@pytest.mark.slow
@pytest.mark.sim
@needs_gl
@pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high")  # metaworld's own policies
@pytest.mark.parametrize(("domain", "task"), [("mw", "reach-v3"), ("fk", "microwave")])
def test_each_domain_is_filmed_showing_the_scene_as_the_arm_moves(domain, task):
    track = film(domain, task, steps=12)
    assert len(track.frames) == 13  # the reset state and every step
    assert [f.step for f in track.frames] == list(range(13))
    first, last = track.image(0), track.image(12)
    assert first.shape == (SMALL[1], SMALL[0], 3) and first.dtype == np.uint8
    # Not blank: a scene has structure (a blank or one-colour image has a std near 0).
    assert first.std() > 20 and last.std() > 20
    # Not frozen: the arm has moved between the first and the last frame.
    assert np.abs(first.astype(int) - last.astype(int)).mean() > 0.5
    assert not any(np.array_equal(track.image(i), track.image(i + 1)) for i in range(12))
    assert track.frames[0].reward is None and all(f.reward is not None for f in track.frames[1:])
    assert len(track.returns) == 1 and track.render_s > 0


@pytest.mark.sim
@needs_gl
@pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high")
def test_every_nth_step_is_filmed_with_the_first_and_the_last():
    track = film("mw", "reach-v3", steps=10, every=4)
    assert [f.step for f in track.frames] == [0, 4, 8, 10]


def _synthetic(key: str, n: int, size=(64, 48), solved_from: int | None = None) -> R.Track:
    w, h = size
    t = R.Track(key, w, h, 1)
    for i in range(n):
        img = np.full((h, w, 3), 40 + 10 * i, np.uint8)
        img[h // 2:, : w // 2] = 200
        solved = solved_from is not None and i >= solved_from
        t.frames.append(R.Frame(0, i, None if i == 0 else 0.5, solved, zlib.compress(img.tobytes())))
    return t


def test_grid_shape_is_the_squarest_grid_or_the_columns_asked():
    assert [R.grid_shape(n) for n in (1, 2, 3, 4, 5, 10, 20)] == [
        (1, 1), (1, 2), (2, 2), (2, 2), (2, 3), (3, 4), (4, 5)]
    assert R.grid_shape(5, cols=1) == (5, 1) and R.grid_shape(2, cols=5) == (1, 2)


def test_the_grid_holds_one_labelled_tile_per_task_and_pads_to_even_sizes():
    tracks = [_synthetic("mw/reach-v3", 3), _synthetic("fk/microwave", 5, solved_from=2),
              _synthetic("mw/push-v3", 4)]
    frames = list(R.compose(tracks))
    assert len(frames) == 5  # the longest track; shorter ones hold their last frame
    assert frames[0].shape == (2 * 48, 2 * 64, 3)  # 3 tiles: 2 x 2, one cell empty
    assert not frames[0][48:, 64:].any()  # the empty cell is black
    # Each tile keeps its image below the label band ...
    assert (frames[0][40:48, :32] == 200).all()
    # ... and the band is darkened, with text drawn on it.
    band = frames[0][:20, :64].astype(int)
    assert band.mean() < 40 + 5 and band.max() > 150
    # The success mark turns green once solved.
    mark = frames[4][:20, 64 + 40:128]
    green = (mark[..., 1].astype(int) - mark[..., 0]) > 60
    assert green.any() and not ((frames[0][:20, 64 + 40:128, 1].astype(int)
                                 - frames[0][:20, 64 + 40:128, 0]) > 60).any()
    odd = list(R.compose([_synthetic("mw/reach-v3", 1, size=(33, 17))]))
    assert odd[0].shape == (18, 34, 3)
    assert list(R.compose([_synthetic("a/b", 2)] * 3, cols=3))[0].shape == (48, 3 * 64, 3)


def test_a_gif_is_written_and_reads_back(tmp_path):
    from PIL import Image

    out = tmp_path / "sub" / "x.gif"
    n = R.write_video(R.compose([_synthetic("mw/reach-v3", 4), _synthetic("fk/kettle", 4)]), out, fps=10)
    assert n == 4 and out.exists() and not list(out.parent.glob(".*partial*"))
    with Image.open(out) as im:
        assert im.format == "GIF" and im.size == (128, 48) and im.n_frames == 4
        im.seek(3)
        assert np.asarray(im.convert("RGB")).std() > 10


def test_an_mp4_is_written_and_reads_back(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as imageio

    out = tmp_path / "x.mp4"
    assert R.write_video(R.compose([_synthetic("mw/reach-v3", 6, size=(64, 48))]), out) == 6
    reader = imageio.get_reader(str(out))
    try:
        frames = list(reader.iter_data())
    finally:
        reader.close()
    assert len(frames) == 6 and frames[0].shape == (48, 64, 3)


def one_line(res, *words):
    assert res.code == 2, (res.out, res.err)
    err = res.err.strip()
    assert "\n" not in err and err.startswith("salctl: error: ")
    for w in words:
        assert w in err, err
    return err


def test_bad_output_suffix_size_and_arguments_are_one_line(cli, tmp_path):
    gif = str(tmp_path / "x.gif")
    one_line(cli("render", "--scripted", "fk/microwave", "--out", str(tmp_path / "x.avi")),
             ".mp4 or .gif", ".avi")
    one_line(cli("render", "--scripted", "fk/microwave", "--out", str(tmp_path / "x")),
             ".mp4 or .gif")
    one_line(cli("render", "--scripted", "fk/microwave", "--size", "big", "--out", gif), "WIDTHxHEIGHT")
    one_line(cli("render", "--out", gif), "run id", "--scripted")
    one_line(cli("render", "abc", "--scripted", "fk/microwave", "--out", gif), "not both")
    one_line(cli("render", "--scripted", "fk/microwave", "--tasks", "fk/kettle", "--out", gif), "--tasks")
    one_line(cli("render", "--scripted", "fk/oven", "--out", gif), "valid tasks", "microwave")
    one_line(cli("render", "--scripted", "dm/reach", "--out", gif), "valid domains")


def test_an_unknown_run_or_database_is_one_line(cli, tmp_path):
    from salctl.db import ResultsDB

    gif = str(tmp_path / "x.gif")
    one_line(cli("render", "abc", "--db", str(tmp_path / "none.db"), "--out", gif),
             "no results database")
    db = str(tmp_path / "r.db")
    ResultsDB(db).close()
    one_line(cli("render", "deadbeef", "--db", db, "--out", gif), "no run 'deadbeef'")


def test_a_run_without_checkpoints_is_one_line(cli, tmp_path):
    from salctl.db import ResultsDB
    from salctl.launch import create_run
    from salctl.presets import PRESETS, make_config

    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        run_id = create_run(store, make_config(PRESETS["mini"], tasks=("mw/reach-v3",)),
                            tmp_path / "runs", "cpu")
    err = one_line(cli("render", run_id, "--db", db, "--out", str(tmp_path / "x.gif")),
                   "has no checkpoint", "salctl runs resume")
    assert run_id in err


def test_no_way_to_render_headless_is_one_line(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    tried = []

    def failing(backend):
        tried.append(backend)
        return f"{backend} is missing"

    with pytest.raises(SalctlError, match="no way to render headless") as e:
        R.headless_gl(failing)
    assert tried == ["egl", "osmesa"] and "\n" not in str(e.value)
    assert "egl is missing" in str(e.value) and "MUJOCO_GL" in str(e.value)


def test_headless_gl_prefers_egl_then_osmesa_and_keeps_a_given_backend(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    assert R.headless_gl(lambda b: None if b == "osmesa" else "no EGL device") == "osmesa"
    import os

    assert os.environ["MUJOCO_GL"] == "osmesa"
    monkeypatch.setenv("MUJOCO_GL", "egl")
    assert R.headless_gl(lambda b: pytest.fail("probed a backend already chosen")) == "egl"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setitem(sys.modules, "mujoco", sys.modules.get("mujoco", object()))
    assert R.headless_gl(lambda b: pytest.fail("probed after MuJoCo was imported")) == "glfw"


@pytest.mark.sim
@needs_gl
def test_a_renderer_that_cannot_start_is_one_line(monkeypatch):
    import mujoco

    from salctl.envs import make_env

    def broken(*a, **k):
        raise RuntimeError("Failed to initialize GLFW\nmore detail")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    env = make_env("mw", "reach-v3", seed=0)
    try:
        with pytest.raises(SalctlError, match="MuJoCo cannot render with MUJOCO_GL=") as e:
            R.Recorder(env, "mw", R.Track("mw/reach-v3", 32, 32, 1))
    finally:
        env.close()
    assert "\n" not in str(e.value) and "Failed to initialize GLFW" in str(e.value)


@pytest.mark.slow
@pytest.mark.sim
@needs_gl
@pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high")
def test_scripted_render_writes_a_grid_gif(cli, tmp_path):
    from PIL import Image

    out = tmp_path / "solve.gif"
    res = cli("render", "--scripted", "mw/reach-v3,fk/microwave", "--steps", "6", "--every", "2",
              "--size", "64x48", "--out", str(out), "--json")
    assert res.code == 0, res.err
    got = json.loads(res.out)
    assert got["tasks"] == ["mw/reach-v3", "fk/microwave"] and got["epoch"] is None
    assert (got["frames"], got["width"], got["height"]) == (4, 128, 48)
    assert set(got["seconds_per_frame"]) == {"mw", "fk"}
    with Image.open(out) as im:
        assert im.size == (128, 48) and im.n_frames == 4


@pytest.mark.slow
@needs_gl
def test_a_run_is_rendered_acting_as_its_evaluation(cli, tmp_path):
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", "mini", "--tasks", "mw/reach-v3,fk/microwave", "--epochs", "1",
              "--device", "cpu", "--db", db, "--json")
    assert res.code == 0, res.err
    run_id = json.loads(res.out)["run_id"]
    out = tmp_path / "run.gif"
    res = cli("render", run_id, "--db", db, "--size", "48x32", "--out", str(out), "--json")
    assert res.code == 0, res.err
    got = json.loads(res.out)
    assert got["epoch"] == 1 and got["tasks"] == ["mw/reach-v3", "fk/microwave"]
    assert got["frames"] == 21  # the mini preset's 20-step episodes and the reset state
    # The episode filmed is evaluation episode 0 of epoch 1, acted the same way: the same
    # success, and (where it did not succeed, so the evaluation did not stop early) the same return.
    [epoch] = json.loads(cli("runs", "show", run_id, "--db", db, "--json").out)["epochs"]
    for key, rec in epoch["tasks"].items():
        assert got["successes"][key] == rec["successes"]
        if rec["successes"] == 0:
            assert got["returns"][key][0] == pytest.approx(rec["mean_return"], rel=1e-9)
    # One task of the run; an unknown epoch, a task the run did not train.
    res = cli("render", run_id, "--db", db, "--tasks", "fk/microwave", "--steps", "3",
              "--size", "48x32", "--out", str(out), "--json")
    assert res.code == 0 and json.loads(res.out)["tasks"] == ["fk/microwave"]
    one_line(cli("render", run_id, "--db", db, "--epoch", "7", "--out", str(out)),
             "no checkpoint of epoch 7", "epoch(s) 1")
    one_line(cli("render", run_id, "--db", db, "--epoch", "x", "--out", str(out)), "--epoch")
    one_line(cli("render", run_id, "--db", db, "--tasks", "mw/push-v3", "--out", str(out)),
             "did not train mw/push-v3", "mw/reach-v3")


@pytest.mark.slow
@pytest.mark.sim
@needs_gl
def test_a_run_recorded_before_paired_evaluation_is_rendered_as_it_was_evaluated(cli, tmp_path):
    """A run whose versions lack ``eval_seeds`` was evaluated with seeds keyed on each domain's
    place (salctl/seeds.py): it resumes so, and its film replays those episodes. The kitchen is
    its second domain, where the two keyings give other start states."""
    import contextlib
    import sqlite3

    from salctl.db import ResultsDB
    from salctl.launch import create_run
    from salctl.presets import config_from_mapping

    db = str(tmp_path / "r.db")
    cfg = config_from_mapping({"preset": "mini", "tasks": ["mw/reach-v3", "fk/microwave"],
                               "train": {"epochs": 1}}, "test")
    with ResultsDB(db) as store:
        run_id = create_run(store, cfg, tmp_path / "runs", "cpu")
        versions = store.get_run(run_id)["versions"]
    del versions["eval_seeds"]
    with contextlib.closing(sqlite3.connect(db)) as conn, conn:
        conn.execute("UPDATE runs SET versions_json = ? WHERE run_id = ?",
                     (json.dumps(versions), run_id))
    assert cli("worker", run_id, "--db", db, "--device", "cpu").code == 0
    res = cli("render", run_id, "--db", db, "--tasks", "fk/microwave", "--size", "48x32",
              "--out", str(tmp_path / "run.gif"), "--json")
    assert res.code == 0, res.err
    got = json.loads(res.out)
    [epoch] = json.loads(cli("runs", "show", run_id, "--db", db, "--json").out)["epochs"]
    rec = epoch["tasks"]["fk/microwave"]
    assert rec["successes"] == got["successes"]["fk/microwave"] == 0  # mini learns nothing
    assert got["returns"]["fk/microwave"][0] == pytest.approx(rec["mean_return"], rel=1e-9)


@pytest.mark.slow
@pytest.mark.sim
@needs_gl
def test_the_command_chooses_a_headless_backend_itself_and_exits_cleanly(tmp_path):
    """With $MUJOCO_GL unset, `salctl render` picks one before MuJoCo loads, and its renderers
    are closed before exit (an unclosed one prints errors from its teardown)."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = tmp_path / "x.gif"
    done = subprocess.run(
        [sys.executable, "-m", "salctl", "render", "--scripted", "mw/reach-v3", "--steps", "2",
         "--size", "32x32", "--out", str(out)],
        env=env, capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert out.exists() and "wrote" in done.stdout
    assert "Exception" not in done.stderr and "Error" not in done.stderr, done.stderr
