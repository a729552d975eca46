"""TwoRoom: geometry, wall/door collision rule, success radius, its state layout and reset ranges.

The generic checks (spaces, env checker, bad input, seeded reset, state round trip) are in test_contract.
"""

import math

import numpy as np
import pytest

from aniso_envs.tworoom import TwoRoomEnv


@pytest.fixture
def env():
    e = TwoRoomEnv(resolution=64)
    e.reset(seed=0)
    return e


def _place(env, agent, target=(180.0, 180.0)):
    return env.set_state(np.array([*agent, *target], dtype=np.float64))


def test_scene_geometry_at_224():
    env = TwoRoomEnv(resolution=224)
    obs = _place(env, (30.0, 180.0))  # agent far from the probed pixels
    img = obs["pixels"][..., 1]  # green: 0 on black, 255 on white
    row = img[150]
    assert np.all(row[107:118] == 0) and row[106] == 255 and row[118] == 255  # wall x in [107, 117]
    col = img[:, 112]
    assert np.all(col[35:64] == 255) and col[34] == 0 and col[64] == 0  # door y in [35, 63]
    assert np.all(img[10:14, 100] == 0) and img[9, 100] == 255 and img[14, 100] == 255  # border
    assert np.all(img[210:214, 100] == 0) and img[214, 100] == 255


def test_agent_blob_is_red_gaussian_sigma_7():
    env = TwoRoomEnv(resolution=224)
    img = _place(env, (60.0, 150.0))["pixels"].astype(int)
    assert tuple(img[150, 60]) == (255, 0, 0)
    # One sigma (7 px) away on white: G = B = 255 * (1 - exp(-1/2)) truncated (the reference), R stays 255.
    g = int(255 * (1 - math.exp(-0.5)))
    assert tuple(img[150, 67]) == (255, g, g) and tuple(img[143, 60]) == (255, g, g)


def test_64px_layout_is_224_layout_over_3_5():
    img = _place(TwoRoomEnv(resolution=64), (30.0, 180.0))["pixels"][..., 1].astype(int)
    # The wall spans reference columns 106.5..117.5 -> output 30.07..33.21: dark at 31-32, white at 29, 34.
    assert img[40, 31] == 0 and img[40, 32] == 0 and img[40, 29] == 255 and img[40, 34] == 255
    # The door (reference rows 34.5..63.5 -> output 9.5..17.79) is open at rows 10-17.
    assert np.all(img[10:18, 31] == 255) and img[20, 31] == 0


def test_wall_blocks_a_crossing_outside_the_door(env):
    _place(env, (97.0, 150.0))
    for _ in range(5):
        obs, *_ = env.step([1.0, 0.0])
    assert obs["proprio"][0] == 99.5  # pushed back to the left of the wall band
    _place(env, (127.0, 150.0))
    obs, *_ = env.step([-1.0, 0.0])
    assert obs["proprio"][0] == 124.5  # mirrored on the right


def test_door_lets_the_agent_through(env):
    _place(env, (95.0, 49.0))
    for _ in range(8):
        obs, *_ = env.step([1.0, 0.0])
    assert obs["proprio"][0] == pytest.approx(135.0)  # 95 + 8 * 5, straight through the door


def test_only_the_new_y_is_tested_against_the_door(env):
    _place(env, (98.0, 68.0))  # old y outside the door, new y = 63 inside (|63 - 49| <= 15.75)
    obs, *_ = env.step([1.0, -1.0])
    assert obs["proprio"].tolist() == [103.0, 63.0]
    _place(env, (98.0, 60.0))  # new y = 65 is outside (16 > 15.75): blocked
    obs, *_ = env.step([1.0, 1.0])
    assert obs["proprio"].tolist() == [99.5, 65.0]


def test_agent_is_clamped_inside_the_border(env):
    _place(env, (22.0, 202.0))
    obs, *_ = env.step([-1.0, 1.0])
    assert obs["proprio"].tolist() == [21.0, 203.0]


def test_success_radius_is_16px(env):
    _place(env, (50.0, 50.0), target=(50.0 + 15.9, 50.0))
    assert env.is_success() and env.outcome() == pytest.approx(15.9 / 16)
    _place(env, (50.0, 50.0), target=(50.0, 50.0 + 16.0))
    assert not env.is_success() and env.outcome() == pytest.approx(1.0)
    assert env.outcome(np.array([0.0, 0.0]), np.array([3.0, 4.0])) == pytest.approx(5 / 16)


def test_info_carries_success_and_outcome(env):
    _place(env, (50.0, 50.0), target=(58.0, 50.0))
    obs, reward, terminated, truncated, info = env.step([0.0, 0.0])
    assert info["is_success"] and info["outcome"] == pytest.approx(0.5)
    assert reward == pytest.approx(-0.5) and not terminated and not truncated


def test_terminate_on_success_option():
    env = TwoRoomEnv(resolution=64, terminate_on_success=True)
    env.reset(seed=0, options={"state": [50.0, 50.0, 70.0, 50.0]})
    _, _, terminated, _, _ = env.step([0.0, 0.0])  # distance 20: not yet
    assert not terminated
    _, _, terminated, _, info = env.step([1.0, 0.0])  # distance 15
    assert terminated and info["is_success"]


def test_reset_samples_the_reference_ranges():
    a = TwoRoomEnv(resolution=64)
    states = np.array([a.reset(seed=s)[0]["state"] for s in range(300)])
    assert states.min() >= 14.0 and states.max() <= 209.0
    assert not np.any((states[:, 0] >= 100) & (states[:, 0] <= 124))  # agent never in the wall band
    assert np.any(states[:, 2] < 112) and np.any(states[:, 2] > 112)  # targets in both rooms


def test_the_state_holds_the_target_as_its_goal(env):
    s = np.array([30.5, 40.25, 150.0, 160.125])  # sub-pixel positions are kept exactly
    obs = env.set_state(s)
    assert np.array_equal(env.get_state(), s) and np.array_equal(obs["state"], s)
    assert np.array_equal(env.get_goal_state(), s[2:])


def test_goal_state_is_independent_of_images(env):
    obs = _place(env, (50.0, 50.0))
    env.set_goal_state([60.0, 50.0])
    assert np.array_equal(env.render(), obs["pixels"])  # the target is not drawn
    assert env.outcome() == pytest.approx(10 / 16)
    goal_img = env.render_goal()
    assert np.array_equal(goal_img, _place(TwoRoomEnv(resolution=64), (60.0, 50.0))["pixels"])


def test_reset_options_set_start_and_goal(env):
    obs, info = env.reset(options={"state": [40.0, 40.0, 0.0, 0.0], "goal_state": [44.0, 43.0]})
    assert obs["state"].tolist() == [40.0, 40.0, 44.0, 43.0]
    assert info["outcome"] == pytest.approx(5 / 16)


def test_a_clipped_action_moves_5_px_per_axis(env):
    _place(env, (50.0, 150.0))
    assert env.step([7.0, -3.0])[0]["proprio"].tolist() == [55.0, 145.0]  # clipped to (1, -1)


# ---- the reference's frames (swm/TwoRoom-v1 _render_frame, restated in torch as it computes them) ----
def _reference_frame(agent_xy):
    """224-px frame of the reference: masks over the whole image, normalised blob, truncation."""
    torch = pytest.importorskip("torch")
    n = 224
    grid = torch.arange(n, dtype=torch.float32)
    gy, gx = torch.meshgrid(grid, grid, indexing="ij")
    img = torch.full((3, n, n), 255, dtype=torch.uint8)
    stripe = (gx >= 112 - 5) & (gx <= 112 + 5)  # wall_thickness // 2 = 5
    door = (gy >= 49 - 14) & (gy <= 49 + 14)
    wall = stripe & ~door
    wall[:, 10:14] = True  # border lines: BORDER_SIZE 14, thickness 4, full length
    wall[:, 210:214] = True
    wall[10:14, :] = True
    wall[210:214, :] = True
    img[:, wall] = 0
    pos = torch.as_tensor(agent_xy, dtype=torch.float32)
    dx, dy = gx - float(pos[0]), gy - float(pos[1])
    dot = torch.exp(-(dx * dx + dy * dy) / (2.0 * 7.0 * 7.0))
    dot = dot / dot.max()
    a = dot.clamp(0, 1)
    out = img.to(torch.float32)
    for c, color in enumerate((255, 0, 0)):
        out[c] = out[c] * (1.0 - a) + float(color) * a
    return out.to(torch.uint8).numpy().transpose(1, 2, 0)


def test_frames_match_the_reference_pixels_at_224():
    """Before: 537 pixels per frame differed by 255 (lines stopped at the box) and ~6 % of the values
    by 1-2 grey levels (rounding). Now only float32 exp's last bit (numpy vs torch) can flip a value
    by 1 after truncation: measured 472 of 30.1 M values over 200 frames."""
    env = TwoRoomEnv(resolution=224)
    rng = np.random.default_rng(0)
    n_diff = n_values = 0
    for _ in range(40):
        agent = rng.uniform(21, 203, 2).astype(np.float32).astype(np.float64)  # the reference holds float32
        ours = env.set_state(np.r_[agent, 100.0, 100.0])["pixels"].astype(int)
        diff = np.abs(ours - _reference_frame(agent))
        assert diff.max() <= 1
        n_diff += int((diff > 0).sum())
        n_values += diff.size
    assert n_diff / n_values < 1e-4


def test_border_lines_and_wall_run_through_the_margin():
    img = _place(TwoRoomEnv(resolution=224), (30.0, 180.0))["pixels"][..., 1]
    assert np.all(img[10:14, :] == 0) and np.all(img[:, 210:214] == 0)  # full-length lines
    assert np.all(img[0:10, 107:118] == 0) and np.all(img[214:, 107:118] == 0)  # wall into the margin
    assert np.all(img[0:10, 0:10] == 255) and np.all(img[0:10, 14:107] == 255)  # margin otherwise white
    assert np.all(img[35:64, 107:118] == 255)  # the door gap


def test_blend_truncates_like_the_reference():
    # Far from the agent the blob's alpha is tiny but not 0: the reference's uint8 cast truncates
    # 255 (1 - a) to 254 out to ~41 px (where 1 - a rounds back to 1 in float32).
    img = _place(TwoRoomEnv(resolution=224), (60.0, 150.0))["pixels"].astype(int)
    assert tuple(img[150, 60 + 35, 1:]) == (254, 254)  # (R: 255 (1 - a) + 255 a lands on 254 or 255)
    assert tuple(img[150, 60 + 45]) == (255, 255, 255)
    g = int(255 * (1 - math.exp(-0.5)))  # one sigma: truncated, not rounded (100, not 101)
    assert tuple(img[150, 67]) == (255, g, g) and g == 100


def test_set_state_refuses_states_outside_the_image(env):
    with pytest.raises(ValueError, match=r"state\[2\]"):
        env.set_state([50.0, 50.0, 300.0, 50.0])
    env.set_state([-20.0, 0.0, 240.0, 224.0])  # within the 10 % margin: accepted
