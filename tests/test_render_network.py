"""jaxhighway.render and jaxhighway.video on road networks (NetworkEnv, merge-v0): frame
shape and colours, obstacles, params validation, jit/vmap, pixel parity with highway-env's
own frames (merge-v0) and road graphics (circular and sine lanes of roundabout-v0, 2 px
lines of intersection-v0), rollout frames."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import x64

import jaxhighway
from jaxhighway import video
from jaxhighway.render import (
    BLUE,
    GREEN,
    GREY,
    OUTLINE,
    RED,
    WHITE,
    YELLOW,
    lighten,
    make_camera,
)

render_module = importlib.import_module("jaxhighway.render")  # `jaxhighway.render` is the function
W, H, S = 600, 150, 5.5
EGO_PX = (75, 180)  # (row, col) of the ego: centering (0.3, 0.5) of 600 x 150
OBSTACLE = (310.0, 8.0)  # merge-v0's obstacle, at the end of the merge lane
PALETTE = {GREY, WHITE, GREEN, BLUE, RED, OUTLINE, YELLOW, lighten(GREEN), lighten(BLUE),
           lighten(RED)}  # fmt: skip


@pytest.fixture(scope="module")
def merge():
    env, params = jaxhighway.make("merge-v0")
    _, state = env.reset(jax.random.key(0), params)
    return env, params, state


def moved(state, slot, xy, heading=0.0):
    """`state` with vehicle `slot` at `xy` [m] and `heading` [rad]."""
    v = state.vehicles
    v = v.replace(position=v.position.at[slot].set(jnp.asarray(xy, v.position.dtype)),
                  heading=v.heading.at[slot].set(heading))  # fmt: skip
    return state.replace(vehicles=v)


def pixel_of(xy, focus):
    """Frame (row, col) of a world point with the camera on `focus` (default camera), as
    highway-env computes it (WorldSurface.pos2pix)."""
    origin = np.asarray(focus, float) - np.array([0.3 * W / S, 0.5 * H / S])
    return int((xy[1] - origin[1]) * S), int((xy[0] - origin[0]) * S)


def test_frame_shape_colours_and_lines(merge):
    env, params, state = merge
    frame = np.asarray(jaxhighway.render(state, env, params=params))
    assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    assert tuple(frame[EGO_PX]) == GREEN
    colours = {tuple(int(c) for c in rgb) for rgb in frame.reshape(-1, 3)}
    assert {GREY, WHITE, GREEN, BLUE} <= colours <= PALETTE
    # At reset the ego (x = 30) sees the two-lane road from x = 0: continuous edges at
    # y = -2 and 6, striped line at y = 2, and the ramp's lane (j, k) at y = 12.5, 16.5.
    white = (frame == WHITE).all(-1)
    rows = [pixel_of((30, y), (30, 4))[0] for y in (-2, 2, 6, 12.5, 16.5)]
    assert sorted(np.flatnonzero(white.any(1))) == rows
    x0 = pixel_of((0, 0), (30, 4))[1]
    for r in (rows[0], rows[2], rows[3], rows[4]):
        assert not white[r, : x0 - 1].any() and white[r, x0 + 1 :].all()
    assert 0.6 < white[rows[1]].mean() < 0.8  # 3 m stripes every 4.33 m


def test_obstacle_drawn_under_vehicles(merge):
    env, params, state = merge
    focus = (300.37, 4.21)  # off round positions: float32 and float64 pixels agree
    state = moved(state, env.controlled[0], focus)
    frame = np.asarray(jaxhighway.render(state, env, params=params))
    r, c = pixel_of(OBSTACLE, focus)
    # A 2 x 2 m yellow square (11 px at 5.5 px/m) with a 1 px outline, blitted at its
    # pixel - 5.5 px (pixels -6..+4 around it).
    assert tuple(frame[r, c]) == YELLOW
    assert tuple(frame[r, c - 6]) == OUTLINE and tuple(frame[r, c + 4]) == OUTLINE
    assert tuple(frame[r - 6, c]) == OUTLINE and tuple(frame[r + 4, c]) == OUTLINE
    assert tuple(frame[r, c - 7]) == GREY and tuple(frame[r + 5, c]) == GREY
    assert (frame == YELLOW).all(-1).sum() == 9 * 9
    # Vehicles are drawn over obstacles (EnvViewer.display: road objects, then traffic).
    on_top = np.asarray(jaxhighway.render(moved(state, 1, OBSTACLE), env, params=params))
    assert tuple(on_top[r, c]) == BLUE and not (on_top == YELLOW).all(-1).any()
    # Obstacles are params: move or rotate one without retracing.
    ob = params.obstacles
    ob = ob.replace(position=ob.position + 1.0, heading=ob.heading + 0.5)
    turned = params.replace(obstacles=ob)
    frame = np.asarray(jaxhighway.render(state, env, params=turned))
    assert tuple(frame[pixel_of((OBSTACLE[0] + 1, OBSTACLE[1] + 1), focus)]) == YELLOW


def test_params_required_and_checked(merge):
    env, params, state = merge
    with pytest.raises(ValueError, match="params"):
        jaxhighway.render(state, env)
    highway_env, highway_params = jaxhighway.make("highway-v0")
    with pytest.raises(ValueError, match="NetworkParams"):
        jaxhighway.render(state, env, params=highway_params)
    batched = jax.tree.map(lambda x: jnp.stack([x, x]), params)
    with pytest.raises(ValueError, match="vmap"):
        jaxhighway.render(state, env, params=batched)
    with pytest.raises(ValueError, match="params"):
        video.render_frames(jax.tree.map(lambda x: x[None], state), env)
    # The straight highway ignores params (these vehicles drawn on its road).
    np.testing.assert_array_equal(
        jaxhighway.render(state, highway_env, params=highway_params),
        jaxhighway.render(state, highway_env),
    )


def test_jit_vmap_over_states_and_params(merge):
    env, params, _ = merge
    states = [env.reset(jax.random.key(k), params)[1] for k in range(3)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *states)
    kwargs = {"width": 400, "height": 60, "centering": (0.1, 0.5)}  # the traffic in view
    f = jax.jit(jax.vmap(lambda s, p: jaxhighway.render(s, env, params=p, **kwargs),
                         in_axes=(0, None)))  # fmt: skip
    frames = np.asarray(f(batch, params))
    assert frames.shape == (3, 60, 400, 3) and frames.dtype == np.uint8
    for k in range(3):
        np.testing.assert_array_equal(frames[k], jaxhighway.render(states[k], env, params=params,
                                                                   **kwargs))  # fmt: skip
    assert not np.array_equal(frames[0], frames[1])
    # render_frames: any leading axes, params shared.
    stacked = jax.tree.map(lambda x: x[:, None], batch)
    out = np.asarray(video.render_frames(stacked, env, params, **kwargs))
    np.testing.assert_array_equal(out[:, 0], frames)
    # Batched params (vmap over them): the obstacle moves with its params.
    state = moved(states[0], env.controlled[0], (300.37, 4.21))
    shifted = jax.tree.map(lambda *x: jnp.stack(x), params, params.replace(
        obstacles=params.obstacles.replace(position=params.obstacles.position - 4.0)))  # fmt: skip
    g = jax.jit(jax.vmap(lambda p: jaxhighway.render(state, env, params=p), in_axes=(0,)))
    pair = np.asarray(g(shifted))
    for frame, dx in zip(pair, (0.0, -4.0), strict=True):
        obstacle = (OBSTACLE[0] + dx, OBSTACLE[1] + dx)
        assert tuple(frame[pixel_of(obstacle, (300.37, 4.21))]) == YELLOW


def _merge_frames(count):
    """(highway-env's rgb_array frame, jaxhighway's frame) pairs of merge-v0: resets, then
    the ego and traffic moved to random spots along the road (the ramp, the merge lane,
    the obstacle)."""
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("highway_env")
    from parity.state_translate import from_highway_env

    hw = gym.make("merge-v0", render_mode="rgb_array")
    rng = np.random.default_rng(0)
    pairs = []
    for k in range(count):
        hw.reset(seed=k)
        u = hw.unwrapped
        if k % 2:
            u.vehicle.position = np.array([rng.uniform(-20, 470), rng.uniform(-4, 18)])
            for v in u.road.vehicles[1:]:
                v.position = v.position + rng.uniform(-3, 3, 2)
        ref = hw.render()
        env, params, state = from_highway_env(hw)
        pairs.append((ref, np.asarray(jaxhighway.render(state, env, params=params))))
    hw.close()
    return pairs


def _agreement(pairs):
    """(white-pixel IoU, differing pixels per frame) over (reference, frame) pairs."""
    white = [((ref == WHITE).all(-1), (mine == WHITE).all(-1)) for ref, mine in pairs]
    union = sum((a | b).sum() for a, b in white)
    iou = sum((a & b).sum() for a, b in white) / union
    return iou, [int((ref != mine).any(-1).sum()) for ref, mine in pairs]


@pytest.mark.parity
def test_merge_pixels_match_highway_env_x64():
    """With x64, frames are highway-env's pixel for pixel: lane lines (the ramp's chords,
    stripes, road ends), the obstacle and straight vehicles. Measured: 0 differing pixels
    in 40 frames (the 12 used here included)."""
    with x64():
        pairs = _merge_frames(12)
    iou, diffs = _agreement(pairs)
    assert iou == 1.0
    assert max(diffs) == 0, diffs


@pytest.mark.parity
def test_merge_pixels_match_highway_env_float32():
    """In float32, lane lines match except where a line end falls within rounding of a
    pixel boundary, and the ego may sit one pixel over (highway-env rounds its own focus
    in float64), as on the highway. Measured: white-pixel IoU 0.99989 over 40 frames (30
    exact, 10 with the ego one pixel over: 46 pixels), 0.99992 over these 12 (8 exact)."""
    pairs = _merge_frames(12)
    iou, diffs = _agreement(pairs)
    assert iou > 0.998, iou
    assert max(diffs) <= 100, diffs
    assert sum(d == 0 for d in diffs) >= 6, diffs


def _road_network(hw_network):
    """highway-env's RoadNetwork rebuilt with jaxhighway.network's lanes (same arguments)."""
    from highway_env.road import lane as hl

    from jaxhighway import network as jn

    net = jn.RoadNetwork()
    for _from, tos in hw_network.graph.items():
        for _to, lanes in tos.items():
            for lane in lanes:
                types = [int(t) for t in lane.line_types]
                if isinstance(lane, hl.CircularLane):
                    new = jn.CircularLane(
                        lane.center, lane.radius, lane.start_phase, lane.end_phase,
                        lane.clockwise, lane.width, types,
                    )  # fmt: skip
                elif isinstance(lane, hl.SineLane):
                    new = jn.SineLane(lane.start, lane.end, lane.amplitude, lane.pulsation,
                                      lane.phase, lane.width, types)  # fmt: skip
                else:
                    new = jn.StraightLane(lane.start, lane.end, lane.width, types)
                net.add_lane(_from, _to, new)
    return net


@pytest.mark.parity
@pytest.mark.parametrize("env_id", ["roundabout-v0", "intersection-v0"])
def test_lane_lines_match_highway_env_road_graphics(env_id):
    """`network_road_layer` on highway-env's own roads vs its RoadGraphics.display, on a
    WorldSurface at several camera positions: roundabout-v0 has circular (both ways),
    sine and straight lanes with striped, continuous and no lines (600 x 600, 1 px lines),
    intersection-v0 turns on arcs at 7.15 px/m (2 px lines). Measured: identical with
    x64, 1 pixel of 60 000 white ones differs in float32 (6 roads, 36 views)."""
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("highway_env")
    pygame = pytest.importorskip("pygame")
    from highway_env.road.graphics import RoadGraphics, WorldSurface
    from highway_env.vehicle import behavior

    # intersection-v0's reset sets IDMVehicle's class constants for every later env
    # (DISTANCE_WANTED, COMFORT_ACC_*): restore them, or later tests see its traffic.
    saved = {k: v for k, v in vars(behavior.IDMVehicle).items() if k.isupper()}
    try:
        hw = gym.make(env_id)
        hw.reset(seed=0)
    finally:
        for k, v in saved.items():
            setattr(behavior.IDMVehicle, k, v)
    u = hw.unwrapped
    cfg = u.config
    w, h, s = cfg["screen_width"], cfg["screen_height"], float(cfg["scaling"])
    centering = tuple(float(c) for c in cfg["centering_position"])
    camera = render_module.Camera(w, h, s, centering, 1, (0,))
    rng = np.random.default_rng(1)
    foci = [u.vehicle.position + rng.uniform(-50, 50, 2) * (k > 0) for k in range(3)]
    with x64():
        net = _road_network(u.road.network)
        lanes, line_types = net.table(jnp.float64), net.spec().line_types
        assert set(np.asarray(lanes.kind).tolist()) >= ({0, 1, 2} if "round" in env_id else {0, 2})
        layer = jax.jit(lambda f: render_module.network_road_layer(f, lanes, camera, line_types))
        for focus in foci:
            surface = WorldSurface((w, h), 0, pygame.Surface((w, h)))
            surface.scaling, surface.centering_position = s, list(centering)
            surface.move_display_window_to(focus)
            RoadGraphics.display(u.road, surface)
            ref = (pygame.surfarray.array3d(surface).transpose(1, 0, 2) == WHITE).all(-1)
            mine = np.asarray(layer(jnp.asarray(focus)))
            assert ref.sum() > 500
            np.testing.assert_array_equal(mine, ref)
    hw.close()


def test_rollout_frames_on_merge(merge):
    env, params, _ = merge
    assert video.episode_steps(env, params) == params.episode_step_cap  # no time limit
    fine = video.frame_env(env)
    assert type(fine) is type(env) and fine.env_config.n_frames == 1
    policy = lambda key, obs: jnp.int32(1)  # noqa: E731  IDLE
    kwargs = {"width": 120, "height": 40}
    frames, info = video.rollout_frames(env, params, policy, jax.random.key(0), num_steps=3,
                                        **kwargs)  # fmt: skip
    assert frames.shape == (1 + info["steps"], 40, 120, 3) and 1 <= info["steps"] <= 3
    assert info["fps"] == 2.0 and len(info["crashed"]) == 1
    _, state = env.reset(jax.random.split(jax.random.key(0))[0], params)  # the rollout's reset
    np.testing.assert_array_equal(frames[0], jaxhighway.render(state, env, params=params,
                                                               **kwargs))  # fmt: skip
    assert not np.array_equal(frames[0], frames[-1])
    assert make_camera(env).width == W
