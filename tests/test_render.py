"""jaxhighway.render and jaxhighway.video: pixels where the vehicles and lane lines are,
colours, camera, vmap, argument validation, highway-env pixel parity, GIF/MP4 output."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import MULTI_AGENT

import jaxhighway
from jaxhighway import video
from jaxhighway.render import (
    BLUE,
    GREEN,
    GREY,
    OUTLINE,
    RED,
    STRIPE_SPACING,
    WHITE,
    lighten,
    make_camera,
)
from jaxhighway.render import render as render_fn

W, H, S = 600, 150, 5.5
EGO_PX = (75, 180)  # (row, col) of the ego: centering (0.3, 0.5) of 600 x 150


@pytest.fixture(scope="module")
def highway():
    env, params = jaxhighway.make("highway-v0")
    _, state = env.reset(jax.random.key(0), params)
    return env, params, state


def place(state, env, xy, heading=None, crashed=None):
    """`state` with the first len(xy) slots moved to `xy` [m] (relative to the ego, the
    ego at (0, 4) world), every other vehicle 1 km ahead (off screen)."""
    v = state.vehicles
    n = v.speed.shape[0]
    pos = np.tile([2000.0, 4.0], (n, 1))
    ego = env.controlled[0]
    order = [ego] + [i for i in range(n) if i != ego]
    for slot, p in zip(order, xy, strict=False):
        pos[slot] = (1000.0 + p[0], 4.0 + p[1])
    hd = np.zeros(n) if heading is None else np.asarray(heading, float)
    cr = np.zeros(n, bool) if crashed is None else np.asarray(crashed, bool)
    v = v.replace(position=jnp.asarray(pos, jnp.float32), heading=jnp.asarray(hd, jnp.float32),
                  crashed=jnp.asarray(cr))  # fmt: skip
    return state.replace(vehicles=v)


def pixel_of(dx, dy):
    """Frame (row, col) of a point (dx, dy) [m] from the ego (default camera)."""
    return int(dy * S + EGO_PX[0]), int(dx * S + EGO_PX[1])


def test_ego_traffic_and_empty_road_pixels(highway):
    env, _, state = highway
    state = place(state, env, [(0, 0), (20, 4)])
    frame = np.asarray(jaxhighway.render(state, env))
    assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    assert tuple(frame[EGO_PX]) == GREEN
    assert tuple(frame[pixel_of(20, 4)]) == BLUE
    # Headlights (front corners, lightened) and the outline of the body.
    assert tuple(frame[pixel_of(2.0, -0.55)]) == lighten(GREEN)
    assert tuple(frame[pixel_of(20 + 2.0, 4 + 0.55)]) == lighten(BLUE)
    assert tuple(frame[EGO_PX[0], pixel_of(-2.5, 0)[1]]) == OUTLINE
    # Empty road (between lane lines, away from vehicles), and behind the ego's rear.
    assert tuple(frame[pixel_of(-20, 2)[0] - 2, pixel_of(-20, 0)[1]]) == GREY
    assert tuple(frame[pixel_of(-4, 0)]) == GREY
    assert {tuple(c) for c in frame.reshape(-1, 3)} == {
        GREY, WHITE, GREEN, BLUE, OUTLINE, lighten(GREEN), lighten(BLUE)
    }  # fmt: skip


def test_lane_lines_where_the_lanes_are(highway):
    env, _, state = highway
    state = place(state, env, [(0, 0)])  # ego in lane 1 (y = 4) at x = 1000
    frame = np.asarray(render_fn(state, env))
    white = (frame == WHITE).all(-1)
    line_y = [-2.0, 2.0, 6.0, 10.0, 14.0]  # lanes 0..3 centred at y = 0, 4, 8, 12
    rows = [pixel_of(0, y - 4)[0] for y in line_y]
    assert sorted(np.flatnonzero(white.any(1))) == rows
    # Road edges are continuous, lines between lanes striped (3 m every 4.33 m).
    for r in (rows[0], rows[-1]):
        assert white[r].all()
    cols = np.arange(W)
    x = 1000 + (cols + 0.5 - EGO_PX[1]) / S
    phase = np.mod(x, STRIPE_SPACING)
    for r in rows[1:-1]:
        assert white[r, (phase > 0.3) & (phase < 2.7)].all()
        assert not white[r, (phase > 3.3) & (phase < 4.0)].any()
        assert 0.6 < white[r].mean() < 0.8


def test_road_starts_at_x0(highway):
    env, _, state = highway
    v = state.vehicles
    ego = env.controlled[0]
    state = state.replace(
        vehicles=v.replace(position=v.position.at[ego].set(jnp.array([10.0, 4.0])))
    )
    frame = np.asarray(render_fn(state, env))
    x0_col = pixel_of(-10, 0)[1]
    edge_row = pixel_of(0, -6)[0]
    assert not (frame[edge_row, : x0_col - 1] == WHITE).all(-1).any()
    assert (frame[edge_row, x0_col + 1 :] == WHITE).all(-1).all()


def test_crashed_rotated_and_draw_order(highway):
    env, _, state = highway
    n = state.vehicles.speed.shape[0]
    xy = [(0, 0), (15, 0), (30, 4), (31, 4)]
    heading = np.zeros(n)
    crashed = np.zeros(n, bool)
    slots = [env.controlled[0], 1, 2, 3]
    heading[slots[1]] = np.pi / 2  # pointing down the frame (+y)
    crashed[slots[2]] = True
    state = place(state, env, xy, heading, crashed)
    frame = np.asarray(render_fn(state, env))
    # Rotated by 90 degrees: long along the rows, narrow along the columns.
    assert tuple(frame[pixel_of(15, 2)]) == BLUE
    assert tuple(frame[pixel_of(17, 0)]) == GREY
    # Slot 2 (crashed, red) is under slot 3 (blue) where they overlap.
    assert tuple(frame[pixel_of(28, 4)]) == RED
    assert tuple(frame[pixel_of(30.5, 4.5)]) == BLUE
    # A crashed ego is red too.
    crashed[slots[0]] = True
    frame = np.asarray(render_fn(place(state, env, xy, heading, crashed), env))
    assert tuple(frame[EGO_PX]) == RED


def test_camera_follows_the_chosen_agent_and_sizes():
    env, params = jaxhighway.make("highway-v0", MULTI_AGENT)
    _, state = env.reset(jax.random.key(1), params)
    f = jax.jit(lambda s, a: render_fn(s, env, agent=a, width=160, height=60, scaling=4.0,
                                       centering=(0.5, 0.5)))  # fmt: skip
    frames = np.asarray(jax.vmap(f, in_axes=(None, 0))(state, jnp.arange(3)))
    assert frames.shape == (3, 60, 160, 3)
    for a in range(3):
        assert tuple(frames[a, 30, 80]) == GREEN
        np.testing.assert_array_equal(frames[a], render_fn(state, env, agent=a, width=160,
                                      height=60, scaling=4.0, centering=(0.5, 0.5)))  # fmt: skip
    assert not np.array_equal(frames[0], frames[1])


def test_vmap_over_envs_and_render_frames(highway):
    env, params, _ = highway
    states = [env.reset(jax.random.key(k), params)[1] for k in range(4)]
    states = jax.tree.map(lambda *x: jnp.stack(x), *states)
    frames = np.asarray(
        jax.jit(jax.vmap(lambda s: render_fn(s, env, width=200, height=50)))(states)
    )
    assert frames.shape == (4, 50, 200, 3)
    for i in range(4):
        for j in range(i):
            assert not np.array_equal(frames[i], frames[j])
    one = jax.tree.map(lambda x: x[2], states)
    np.testing.assert_array_equal(frames[2], render_fn(one, env, width=200, height=50))
    # render_frames: any leading axes (time, envs).
    stacked = jax.tree.map(lambda x: x.reshape(2, 2, *x.shape[1:]), states)
    out = np.asarray(video.render_frames(stacked, env, width=200, height=50))
    np.testing.assert_array_equal(out.reshape(frames.shape), frames)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"width": 0}, "width"),
        ({"width": 600.0}, "width"),
        ({"height": "150"}, "height"),
        ({"height": True}, "height"),
        ({"scaling": -1.0}, "scaling"),
        ({"scaling": jnp.asarray(5.5)}, "scaling"),
        ({"centering": (0.3,)}, "centering"),
        ({"centering": (0.3, float("nan"))}, "centering"),
        ({"agent": 1}, "agent"),
        ({"agent": jnp.zeros(2, jnp.int32)}, "agent"),
    ],
)
def test_bad_arguments_raise(highway, kwargs, name):
    env, _, state = highway
    with pytest.raises(ValueError, match=name):
        render_fn(state, env, **kwargs)


def test_traced_size_and_batched_state_raise(highway):
    env, params, state = highway
    with pytest.raises(ValueError, match="width"):
        jax.jit(lambda s, w: render_fn(s, env, width=w))(state, 600)
    batched = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    with pytest.raises(ValueError, match="vmap"):
        render_fn(batched, env)
    with pytest.raises(ValueError, match="env"):
        render_fn(state, params)
    assert make_camera(env.env_config).width == W


@pytest.mark.parity
def test_pixels_match_highway_env():
    """Straight vehicles and lane lines match highway-env's rgb_array frame pixel for pixel;
    only the ego may sit one pixel over (highway-env rounds its own focus in float64)."""
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("highway_env")
    from parity.state_translate import from_highway_env

    hw = gym.make("highway-v0", render_mode="rgb_array")
    hw.reset(seed=3)
    ref = hw.render()
    env, _, state = from_highway_env(hw)
    hw.close()
    mine = np.asarray(render_fn(state, env))
    assert ref.shape == mine.shape
    rows, cols = np.nonzero((ref != mine).any(-1))
    ego_box = (np.abs(rows - EGO_PX[0]) <= 7) & (np.abs(cols - EGO_PX[1]) <= 16)
    assert ego_box.all(), list(zip(rows[~ego_box], cols[~ego_box], strict=True))[:10]
    assert len(rows) < 100


@pytest.mark.parity
@pytest.mark.slow  # the default suite's time budget: tests/test_grayscale.py's frames too
def test_frames_with_turning_vehicles_are_highway_envs_x64(x64):
    """With x64 every frame of a random-action episode equals highway-env's rgb_array
    frame, the sprites of lane-changing vehicles (pygame's rotation) included."""
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("highway_env")
    from parity.lockstep import make_policy
    from parity.state_translate import from_highway_env

    hw = gym.make("highway-fast-v0", render_mode="rgb_array")
    hw.reset(seed=1)
    act, rng = make_policy("random", 1, False), np.random.default_rng(1)
    env, _, _ = from_highway_env(hw)
    draw = jax.jit(lambda s: jaxhighway.render(s, env))
    turning = 0
    for t in range(12):
        _, _, state = from_highway_env(hw)
        turning += int(np.sum(np.abs(np.asarray(state.vehicles.heading)) > 2 * np.pi / 180))
        np.testing.assert_array_equal(np.asarray(draw(state)), hw.render(), err_msg=f"step {t}")
        _, _, terminated, truncated, _ = hw.step(act(t, rng))
        if terminated or truncated:
            break
    hw.close()
    assert turning > 0


def test_frame_env_replays_the_step_frame_by_frame():
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 6,
                                                      "simulation_frequency": 3})  # fmt: skip
    fine = video.frame_env(env)
    assert fine.env_config.n_frames == 1 and env.env_config.n_frames == 3

    @jax.jit
    def both(key):
        _, s = env.reset_env(key, params)
        _, coarse, *_ = env.step_env(key, s, 3, params)

        def frame(s, i):
            return fine.step_env(key, s, jnp.where(i == 0, 3, 1), params)[1], None

        return coarse.vehicles, jax.lax.scan(frame, s, jnp.arange(3))[0].vehicles

    coarse, replay = both(jax.random.key(3))
    np.testing.assert_allclose(replay.position, coarse.position, rtol=0, atol=1e-4)
    np.testing.assert_allclose(replay.speed, coarse.speed, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(replay.target_lane_index, coarse.target_lane_index)


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # imageio-ffmpeg's subprocess
def test_rollout_to_gif_and_mp4(tmp_path):
    iio = pytest.importorskip("imageio.v3")
    env, params = jaxhighway.make(
        "highway-fast-v0", {"vehicles_count": 5, "duration": 3, "simulation_frequency": 3}
    )
    policy = lambda key, obs: jnp.int32(3)  # noqa: E731  FASTER
    kwargs = {"width": 120, "height": 40, "every_frame": True}
    info = video.rollout_gif(env, params, policy, jax.random.key(0), tmp_path / "r.gif", **kwargs)
    n = env.env_config.n_frames
    assert info["frames"] == 1 + info["steps"] * n and info["fps"] == 2 * 3
    assert 1 <= info["steps"] <= 3
    gif = iio.imread(tmp_path / "r.gif")
    assert gif.shape == (info["frames"], 40, 120, 3)
    frames, again = video.rollout_frames(env, params, policy, jax.random.key(0), **kwargs)
    np.testing.assert_array_equal(gif, frames)  # the GIF palette is exact
    assert tuple(frames[-1, 20, 36]) in (GREEN, RED)
    # Consecutive frames move (the smooth video has distinct intermediate frames).
    assert not np.array_equal(frames[1], frames[2])
    pytest.importorskip("imageio_ffmpeg")
    mp4 = video.write_video(tmp_path / "r.mp4", frames, info["fps"])
    assert mp4.stat().st_size > 0
    with pytest.raises(ValueError, match="path"):
        video.write_video(tmp_path / "r.avi", frames, 2.0)
