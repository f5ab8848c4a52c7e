"""The built-in simulator: Gymnasium contract, determinism, rendering, physics, race rules."""

import json

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import kartrl  # noqa: F401
from kartrl.envs.actions import ACTION_SETS, action_set
from kartrl.envs.kart import make_env
from kartrl.envs.sim.kart_env import KartEnv
from kartrl.envs.sim.physics import KartParams, max_curvature
from kartrl.envs.sim.track import TRACK_DIR, TRACK_NAMES, TrackError

GAS = np.array([0, 0, 1, 0, 0], np.float32)


@pytest.mark.parametrize("track", TRACK_NAMES)
def test_check_env_full_size_rgb(track):
    env = gym.make("kartrl/Kart-v0", track=track)
    assert env.observation_space.shape == (480, 640, 3)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("track", TRACK_NAMES)
def test_check_env_small_grey_with_render(track):
    env = gym.make(
        "kartrl/Kart-v0", track=track, obs_size=(60, 80), grayscale=True, render_mode="rgb_array"
    )
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (60, 80) and obs.dtype == np.uint8
    assert env.render().shape == (480, 640, 3)


def test_same_seed_same_race():
    def rollout(seed):
        env = make_env("mountain", obs_size=(48, 64), start_jitter=True, seed=seed)
        obs, _ = env.reset(seed=seed)
        frames, rewards = [obs], []
        rng = np.random.default_rng(0)
        for _ in range(60):
            obs, r, te, tr, _ = env.step(int(rng.integers(5)))
            frames.append(obs)
            rewards.append(r)
        return np.stack(frames), np.array(rewards)

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0][0], c[0][0])  # jitter differs between seeds


@pytest.mark.parametrize("track", TRACK_NAMES)
def test_small_render_looks_like_full_render_resized(track):
    big = KartEnv(track, obs_size=(480, 640), grayscale=False)
    small = KartEnv(track, obs_size=(240, 320), grayscale=True)
    for env in (big, small):
        env.reset(seed=0)
        for _ in range(40):
            env.step(np.array([25, 0, 1, 0, 0], np.float32))
    shrunk = cv2.resize(
        cv2.cvtColor(big._observe(), cv2.COLOR_RGB2GRAY), (320, 240), interpolation=cv2.INTER_AREA
    )
    diff = np.abs(shrunk.astype(int) - small._observe().astype(int))
    # texture noise aliases differently at the two sizes; the picture itself must agree
    assert diff.mean() < 8, diff.mean()
    blur = lambda im: cv2.GaussianBlur(im.astype(np.float32), (0, 0), 3)  # noqa: E731
    assert np.abs(blur(shrunk) - blur(small._observe())).mean() < 4


def test_bad_input_raises_clear_errors():
    with pytest.raises(TrackError, match="unknown track 'moon'"):
        KartEnv("moon")
    with pytest.raises(ValueError, match="obs_size"):
        KartEnv("farm", obs_size=(10, 640))
    with pytest.raises(ValueError, match="obs_size"):
        KartEnv("farm", obs_size=(240,))
    env = KartEnv("farm", obs_size=(48, 64))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="5 finite numbers"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="unknown action set"):
        make_env("farm", action_set="nope")


def test_track_from_a_json_file(tmp_path):
    spec = json.loads((TRACK_DIR / "farm.json").read_text())
    spec["name"] = "square"
    spec["control_points"] = [[0, 0], [120, 0], [120, 120], [0, 120]]
    path = tmp_path / "square.json"
    path.write_text(json.dumps(spec))
    env = KartEnv(str(path), obs_size=(48, 64), grayscale=True)
    obs, info = env.reset(seed=0)
    assert env.track.name == "square" and 450 < env.track.length < 560
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(TrackError, match="malformed track file"):
        KartEnv(str(bad))


def test_frame_skip_equals_repeated_single_frames():
    one = KartEnv("raceway", obs_size=(48, 64), grayscale=True)
    four = KartEnv("raceway", obs_size=(48, 64), grayscale=True, frame_skip=4)
    one.reset(seed=0)
    four.reset(seed=0)
    action = np.array([-30, 0, 1, 0, 0], np.float32)
    total = 0.0
    for _ in range(4 * 25):
        obs1, r, *_, info1 = one.step(action)
        total += r
    reward4 = 0.0
    for _ in range(25):
        obs4, r, *_, info4 = four.step(action)
        reward4 += r
    assert np.array_equal(obs1, obs4)
    assert np.allclose(info1["pose"], info4["pose"]) and total == pytest.approx(reward4)
    assert info4["race_time"] == pytest.approx(100 / 30)


def test_gas_accelerates_to_top_speed_and_off_road_slows():
    params = KartParams()
    env = KartEnv("raceway", obs_size=(32, 32), grayscale=True)
    env.reset(seed=0)
    for _ in range(200):  # down the long straight
        *_, info = env.step(GAS)
    speed = info["pose"][3]
    assert 0.9 * params.top_speed < speed <= params.top_speed
    assert not info["off_road"]
    for _ in range(90):  # steer off into the grass and hold the gas
        *_, info = env.step(np.array([80, 0, 1, 0, 0], np.float32))
    for _ in range(60):
        *_, info = env.step(GAS)
    assert info["off_road"] and info["pose"][3] <= params.offroad_top_speed + 1e-6


def test_offroad_cost_charges_each_frame_off_the_road_and_nothing_on_it():
    plain = KartEnv("raceway", obs_size=(32, 32), grayscale=True)
    costly = KartEnv("raceway", obs_size=(32, 32), grayscale=True, offroad_cost=0.25)
    plain.reset(seed=0)
    costly.reset(seed=0)
    right = np.array([80, 0, 1, 0, 0], np.float32)
    off_frames, extra = 0, 0.0
    for action in [GAS] * 200 + [right] * 90 + [GAS] * 60:  # the straight, then into the grass
        _, r_plain, *_, info = plain.step(action)
        _, r_costly, *_ = costly.step(action)
        off_frames += info["off_road"]
        extra += r_plain - r_costly
        if off_frames == 0:
            assert r_costly == r_plain  # on the road the cost is nothing
    assert off_frames > 30 and extra == pytest.approx(0.25 * off_frames)
    with pytest.raises(ValueError, match="offroad_cost"):
        KartEnv("raceway", offroad_cost=-1.0)


def test_brake_then_reverse_and_r_scrubs_speed():
    env = KartEnv("raceway", obs_size=(32, 32), grayscale=True)
    env.reset(seed=0)
    for _ in range(60):
        *_, info = env.step(GAS)
    fast = info["pose"][3]
    *_, info = env.step(np.array([0, 0, 0, 0, 1], np.float32))  # R alone: the paper's brake
    assert info["pose"][3] < fast
    for _ in range(60):
        *_, info = env.step(np.array([0, 0, 0, 1, 0], np.float32))  # B: brake, then reverse
    assert info["pose"][3] < 0
    assert max_curvature(2.0, KartParams()) > 3 * max_curvature(20.0, KartParams())


def test_cliff_walls_stop_the_kart():
    env = KartEnv("mountain", obs_size=(32, 32), grayscale=True)
    env.reset(seed=0)
    hits = []
    for _ in range(200):  # hard left into the cliff
        *_, info = env.step(np.array([-80, 0, 1, 0, 0], np.float32))
        hits.append(info["wall_hit"])
    assert any(hits)
    x, y = info["pose"][:2]
    assert env.track.surface_at(x, y) != 2  # never inside the wall
    assert abs(info["pose"][3]) < 5.0


def _into_the_cliff(env: KartEnv) -> tuple[int, int, dict]:
    """Hard left into mountain's cliff until the race ends: (steps, first wall step, info)."""
    env.reset(seed=0)
    first_hit, steps = None, 0
    while True:
        steps += 1
        *_, terminated, truncated, info = env.step(np.array([-80, 0, 1, 0, 0], np.float32))
        if info["wall_hit"] and first_hit is None:
            first_hit = steps
        if terminated or truncated:
            return steps, first_hit, info


def test_the_wall_rule_ends_a_race_held_against_a_wall():
    steps, first_hit, info = _into_the_cliff(KartEnv("mountain", obs_size=(32, 32)))
    assert info["stalled"] and info["landmark"] == 0 and steps == 300  # 10 s: the env's own rule
    env = KartEnv("mountain", obs_size=(32, 32), wall_seconds=0.5)
    wall_steps, wall_first, info = _into_the_cliff(env)
    assert info["dnf"] and info["stalled"] and not info["finished"]
    assert wall_first == first_hit  # the same drive until then
    assert 15 <= wall_steps - wall_first + 1 < 60  # 0.5 s = 15 frames against the wall, and soon
    state = env.get_state()
    assert state["race"]["_wall_since_landmark"] >= 15
    del state["race"]["_wall_since_landmark"]  # a state saved before the rule existed
    env.set_state(state)
    assert env._wall_since_landmark == 0
    del state["race"]["_distance"]  # any other missing field is a broken state
    with pytest.raises(KeyError):
        env.set_state(state)
    with pytest.raises(ValueError, match="wall_seconds"):
        KartEnv("farm", obs_size=(32, 32), wall_seconds=-1)


def test_the_wall_rule_leaves_a_clean_drive_alone():
    from kartrl.visualize.frames import ExpertOnActions

    ends = []
    for wall_seconds in (0.0, 0.5):
        env = make_env("mountain", obs_size=(32, 32), frame_skip=4, action_set="paper",
                       wall_seconds=wall_seconds)  # fmt: skip
        driver = ExpertOnActions("paper")
        obs, info = env.reset(seed=3)
        driver.reset(env)
        steps = 0
        while True:
            obs, _, terminated, truncated, info = env.step(driver.act(obs, info))
            steps += 1
            if terminated or truncated:
                break
        ends.append((steps, info["finished"]))
    assert ends[0] == ends[1] and ends[0][1]  # the rounded expert never touches a wall


@pytest.mark.parametrize("track", TRACK_NAMES)
def test_driving_straight_with_gas_only_is_a_dnf(track):
    env = KartEnv(track, obs_size=(32, 32), grayscale=True)
    env.reset(seed=0)
    while True:
        _, _, terminated, truncated, info = env.step(GAS)
        if terminated or truncated:
            break
    assert truncated and info["dnf"] and not info["finished"]
    assert info["race_time"] < 60


def test_time_limit_truncates_as_dnf():
    env = KartEnv("farm", obs_size=(32, 32), grayscale=True, time_limit=2.0)
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        _, _, terminated, truncated, info = env.step(GAS)
        if terminated or truncated:
            break
    assert truncated and info["dnf"] and steps == 60
    with pytest.raises(RuntimeError, match="reset"):
        env.step(GAS)


def test_landmark_rewards_grow_towards_the_finish():
    env = KartEnv("farm", obs_size=(32, 32), grayscale=True, step_cost=0.0)
    pay = env._landmark_pay
    assert len(pay) == 120 and np.all(np.diff(pay) > 0)
    assert pay[0] == pytest.approx(1.0) and pay[-1] == pytest.approx(3.0)
    assert env.finish_reward > 10 * pay.max()  # the big final reward


def test_action_sets():
    names, vectors = action_set("paper")
    assert names == ["left", "right", "backwards", "straight", "brake"]
    assert vectors.tolist() == [
        [-40, 0, 1, 0, 0],
        [40, 0, 1, 0, 0],
        [0, 0, 0, 1, 0],
        [0, 0, 1, 0, 0],
        [0, 0, 0, 0, 1],
    ]
    _, mk64 = action_set("mk64")
    assert mk64.shape == (12, 5) and mk64[3].tolist() == [0, -80, 0, 1, 0]
    assert set(ACTION_SETS) >= {"paper", "mk64", "fine"}
    env = make_env("farm", obs_size=(32, 32), action_set="mk64")
    assert env.action_space.n == 12


def test_progress_reward_pays_the_metres_driven_along_the_centre_line():
    plain = make_env("farm", obs_size=(32, 32), action_set=None, seed=3)
    paid = make_env("farm", obs_size=(32, 32), action_set=None, seed=3, progress_reward=0.5)
    gas = np.array([0, 0, 1, 0, 0], np.float32)
    start = paid.unwrapped._distance
    extra = 0.0
    for _ in range(120):
        extra += paid.step(gas)[1] - plain.step(gas)[1]
    travelled = paid.unwrapped._distance - start
    assert travelled > 20 and extra == pytest.approx(0.5 * travelled, rel=1e-6)
