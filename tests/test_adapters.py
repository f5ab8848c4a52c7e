"""The adapter layer: one contract for every env kind, and each adapter's own conversions.

The Mario Kart 64 adapter runs against ``tests/fake_mupen64plus`` (old gym API, real env ids,
HUD progress line drawn on synthetic 480x640 frames): no emulator, no ROM.
"""

import shutil
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import kartrl  # noqa: F401
from kartrl.envs.actions import ACTION_SETS
from kartrl.envs.adapters import make_agent_env, parse_env_kwargs
from kartrl.envs.mk64 import (
    CHECKPOINTS,
    N_CHECKPOINTS,
    HudProgress,
    Mk64Env,
    mk64_env_id,
    read_hud_progress,
)
from kartrl.errors import KartrlError

FAKE = Path(__file__).parent / "fake_mupen64plus"
SIZE = (48, 64)
RACE_KEYS = {"finished", "dnf", "race_time", "landmark", "progress", "laps_completed"}
PIXEL_ENV = "gym:pixel_envs:kartrl_test/PixelRace-v0"


# --- the fake gym-mupen64plus ------------------------------------------------------------
def _forget_fake_modules():
    for name in list(sys.modules):
        if name in ("gym", "gym_mupen64plus") or name.startswith(("gym.", "gym_mupen64plus.")):
            del sys.modules[name]


@pytest.fixture
def fake_mupen(tmp_path, monkeypatch):
    """Install the fake gym-mupen64plus; ``rom``/``emulator``/``plugin=False`` leave parts out."""

    def install(rom=True, emulator=True, plugin=True):
        root = tmp_path / "site"
        shutil.copytree(FAKE, root, ignore=shutil.ignore_patterns("__pycache__", "*.md"))
        emu = tmp_path / "bin" / "mupen64plus"
        emu.parent.mkdir()
        emu.write_text("#!/bin/sh\nexit 0\n")
        emu.chmod(0o755)
        driver = tmp_path / "mupen64plus-input-bot.so"
        if plugin:
            driver.write_bytes(b"\x7fELF")
        (root / "gym_mupen64plus/envs/config.yml").write_text(
            f"FRAME_SKIP: 5\nMUPEN_CMD: {emu if emulator else 'no-such-mupen64plus'}\n"
            f"INPUT_DRIVER_PATH: {driver}\nUSE_XVFB: False\n"
        )
        if rom:
            (root / "gym_mupen64plus/ROMs").mkdir()
            (root / "gym_mupen64plus/ROMs/marioKart.n64").write_bytes(b"\x80\x37\x12\x40")
        monkeypatch.delenv("EXTERNAL_EMULATOR", raising=False)
        _forget_fake_modules()
        monkeypatch.syspath_prepend(str(root))
        return root

    yield install
    _forget_fake_modules()


def _hud():
    from gym_mupen64plus.envs.MarioKart64 import hud

    return hud


def _game(env):
    """The fake MarioKartEnv under an adapter's wrappers."""
    return env.unwrapped._game


# --- one contract, every adapter ---------------------------------------------------------
KINDS = ["kart", "mk64", "carracing", "gym"]


@pytest.fixture(params=KINDS)
def agent_env(request, fake_mupen):
    """A factory ``make(seed)`` for each env kind at a small observation size."""
    kind = request.param
    if kind == "mk64":
        fake_mupen()
    name = {"gym": PIXEL_ENV}.get(kind, kind)
    made = []

    def make(seed=None, **kwargs):
        env = make_agent_env(name, obs_size=SIZE, seed=seed, **kwargs)
        made.append(env)
        return env

    make.kind = kind
    yield make
    for env in made:
        env.close()


def test_spaces_and_step_api(agent_env):
    env = agent_env(seed=0)
    assert env.observation_space == spaces.Box(0, 255, SIZE, np.uint8)
    assert isinstance(env.action_space, spaces.Discrete) and env.action_space.n >= 3
    obs, info = env.reset(seed=0)
    assert obs.shape == SIZE and obs.dtype == np.uint8 and env.observation_space.contains(obs)
    assert set(info) >= RACE_KEYS and not info["finished"] and not info["dnf"]
    for action in range(3):
        result = env.step(action)
        assert len(result) == 5
        obs, reward, terminated, truncated, info = result
        assert env.observation_space.contains(obs)
        assert isinstance(float(reward), float)
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        assert set(info) >= RACE_KEYS
        assert isinstance(info["landmark"], int) and 0.0 <= info["progress"] <= 1.0
        assert info["race_time"] > 0


def test_same_seed_same_episode(agent_env):
    if agent_env.kind == "mk64":
        pytest.skip("the emulator cannot be seeded")

    def rollout():
        env = agent_env(seed=3)
        obs, _ = env.reset(seed=3)
        frames, rewards = [obs], []
        for a in [1, 1, 2, 0, 1]:
            obs, r, *_ = env.step(a)
            frames.append(obs)
            rewards.append(r)
        return np.stack(frames), rewards

    (f1, r1), (f2, r2) = rollout(), rollout()
    assert np.array_equal(f1, f2) and r1 == r2


def test_gymnasium_env_checker(agent_env):
    # the close check re-makes the env from env.spec: every wrapper records its arguments
    check_env(agent_env(), skip_render_check=True)


def test_colour_observations(agent_env):
    env = agent_env(grayscale=False)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (*SIZE, 3) and env.observation_space.contains(obs)


# --- Mario Kart 64 -----------------------------------------------------------------------
def test_mk64_sends_python_lists_of_ints(fake_mupen):
    fake_mupen()
    for name, vectors in ACTION_SETS.items():
        env = make_agent_env("mk64", obs_size=SIZE, action_set=name)
        env.reset()
        for i, (_, vector) in enumerate(vectors):
            env.step(i)
            sent = _game(env).sent_actions[-1]
            assert type(sent) is list and all(type(v) is int for v in sent)
            assert sent == [int(v) for v in vector]
    raw = Mk64Env("farm")
    raw.reset()
    raw.step(np.array([-33.4, 0, 0.9, 0.2, 0.0], np.float32))
    assert _game(raw).sent_actions[-1] == [-33, 0, 1, 0, 0]


def test_fake_rejects_numpy_actions_like_the_real_env(fake_mupen):
    fake_mupen()
    import gym as old_gym
    import gym_mupen64plus  # noqa: F401  (registers the envs)

    env = old_gym.make("Mario-Kart-Luigi-Raceway-v0")
    assert not isinstance(env.reset(), tuple)  # old API: the frame only
    with pytest.raises((ValueError, TypeError)):
        env.step(np.array([0, 0, 1, 0, 0]))
    obs, reward, done, info = env.step([0, 0, 1, 0, 0])
    assert obs.shape == (480, 640, 3) and info == {} and done is False


def test_mk64_gymnasium_api_and_time_limit_is_truncation(fake_mupen):
    fake_mupen()
    env = Mk64Env("raceway")
    assert env.max_episode_steps == 1250 and env.polls_per_step == 5
    obs, info = env.reset()
    assert obs.shape == (480, 640, 3) and obs.dtype == np.uint8
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step([0, 0, 0, 0, 1])  # R alone: no drive
        steps += 1
    assert steps == 1250 and truncated and not terminated
    assert info["dnf"] and not info["finished"] and info["landmark"] == 0
    assert info["race_time"] == pytest.approx(1250 * 5 / 30)


def test_mk64_race_end_is_termination_with_landmark_reward(fake_mupen):
    fake_mupen()
    env = make_agent_env("mk64", obs_size=SIZE, action_set="paper", frame_skip=None)
    env.reset()
    straight = 3  # paper: left, right, backwards, straight, brake
    total, steps, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        _, reward, terminated, truncated, info = env.step(straight)
        total += reward
        steps += 1
    assert terminated and not truncated and info["finished"] and not info["dnf"]
    assert steps == -(-3 * N_CHECKPOINTS // 10)  # 2 checkpoints a poll, 5 polls a step
    assert info["landmark"] == info["landmarks_total"] == 60 and info["progress"] == 1.0
    assert info["laps_completed"] == 3
    pay = sum(1 + 2 * k / 59 for k in range(60))  # 1x to 3x, closer to the finish pays more
    assert total == pytest.approx(pay + 100.0 - 0.025 * steps)
    assert info["env_reward"] == 5 * (1250 - (steps - 1)) + 1000  # gym-mupen64plus' finish


def test_mk64_env_reward_and_discrete_env(fake_mupen):
    fake_mupen()
    env = Mk64Env("mountain", reward="env")
    env.reset()
    _, reward, *_ = env.step([0, 0, 1, 0, 0])
    assert reward == pytest.approx(-0.1)
    discrete = make_agent_env(
        "mk64", obs_size=SIZE, action_set="mk64", env_kwargs={"discrete": True, "reward": "env"}
    )
    assert discrete.unwrapped.env_id == "Mario-Kart-Discrete-Moo-Moo-Farm-v0"
    discrete.reset()
    _, reward, *_ = discrete.step(1)  # STRAIGHT: a new checkpoint pays +0.5 in the discrete env
    assert reward == pytest.approx(0.5) and _game(discrete).sent_actions[-1] == 1
    with pytest.raises(KartrlError, match="12 actions"):
        make_agent_env("mk64", action_set="paper", env_kwargs={"discrete": True})


def test_mk64_frame_skip_sets_emulator_polls(fake_mupen):
    fake_mupen()
    env = make_agent_env("mk64", obs_size=SIZE, frame_skip=4)
    env.reset()
    env.step(3)
    game = _game(env)
    assert game.controller_server.frame_skip == 4 and len(game.controller_server.polls) == 4
    assert env.unwrapped.max_episode_steps == 1250
    short = Mk64Env("farm", max_episode_steps=7)
    short.reset()
    assert [short.step([0, 0, 0, 0, 0])[3] for _ in range(7)] == [False] * 6 + [True]


def test_mk64_track_names():
    assert mk64_env_id("farm") == "Mario-Kart-Moo-Moo-Farm-v0"
    assert mk64_env_id("raceway") == "Mario-Kart-Luigi-Raceway-v0"
    assert mk64_env_id("mountain") == "Mario-Kart-Choco-Mountain-v0"
    assert mk64_env_id("mountain", discrete=True) == "Mario-Kart-Discrete-Choco-Mountain-v0"
    assert mk64_env_id("Moo Moo Farm") == mk64_env_id("moomoofarm") == mk64_env_id("farm")
    assert mk64_env_id("dks jungle parkway") == "Mario-Kart-DKs-Jungle-Parkway-v0"
    assert mk64_env_id("Mario-Kart-Discrete-Luigi-Raceway-v0") == (
        "Mario-Kart-Discrete-Luigi-Raceway-v0"
    )
    with pytest.raises(KartrlError, match="unknown Mario Kart 64 track 'moon'"):
        mk64_env_id("moon")


def test_mk64_track_reaches_the_emulator(fake_mupen):
    fake_mupen()
    for track, course in [("farm", "MooMooFarm"), ("raceway", "LuigiRaceway")]:
        assert _game(Mk64Env(track)).course == course


# --- the HUD progress line on synthetic frames ---------------------------------------------
def test_hud_checkpoints_are_the_fake_games_line(fake_mupen):
    fake_mupen()
    assert N_CHECKPOINTS == 927 == len(_hud().BLOCKS)
    assert [tuple(c) for c in CHECKPOINTS] == _hud().BLOCKS


@pytest.mark.parametrize("position", [0, 1, 7, 463, 926, 927, 928, 1500, 1854, 1855, 2780, 2781])
def test_read_hud_progress_over_three_laps(fake_mupen, position):
    fake_mupen()
    frame = _hud().draw_frame(position, rng=np.random.default_rng(position))
    lap, checkpoint = read_hud_progress(frame)
    expected_lap = 1 if position <= 927 else 2 if position <= 1854 else 3
    assert lap == expected_lap
    assert (lap - 1) * 927 + checkpoint + 1 == position or (position == 0 and checkpoint == -1)


@pytest.mark.parametrize("position", [40, 500, 1000, 2000])
def test_hud_progress_reads_through_the_icon_and_stray_pixels(fake_mupen, position):
    fake_mupen()
    frame = _hud().draw_frame(position)
    frame[30:50, 56:80] = (200, 40, 40)  # the driver's icon covers checkpoints 0 to 7
    frame[36:38, 400:402] = (255, 0, 0) if position < 1854 else (0, 0, 255)  # a stray block
    lap = position // 927 + 1
    assert read_hud_progress(frame) == (lap, position - (lap - 1) * 927 - 1)


def test_hud_landmarks_pay_once_and_skip_glitches(fake_mupen):
    fake_mupen()
    draw = _hud().draw_frame
    hud = HudProgress(laps=3, landmarks_per_lap=20, max_advance=100)
    per_landmark = 3 * 927 / 60
    reached = []
    for p in range(0, 200, 5):
        reached += list(hud.update(draw(p)))
    assert reached == list(range(int(195 // per_landmark)))
    assert hud.position == 195 and hud.lap == 1
    assert list(hud.update(draw(100))) == []  # backwards: the line is un-drawn, nothing paid
    assert hud.position == 100 and hud.best == 195
    assert list(hud.update(draw(190))) == []  # driving it again pays nothing twice
    assert list(hud.update(draw(2000))) == []  # one wild reading: not believed
    assert list(hud.update(draw(195))) == [] and hud.position == 195 and hud.landmark == 4
    assert list(hud.update(draw(1500))) == [] and hud.position == 195  # a jump, unconfirmed
    confirmed = list(hud.update(draw(1520)))  # confirmed by the next reading
    assert hud.position == 1520 and confirmed == list(range(4, int(1520 // per_landmark)))


# --- missing dependencies ------------------------------------------------------------------
def _one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text
    return text


def test_mk64_without_gym_mupen64plus_fails_in_one_line():
    _forget_fake_modules()
    with pytest.raises(KartrlError) as exc:
        make_agent_env("mk64")
    text = _one_line(exc)
    assert "gym-mupen64plus is not installed" in text and "docs/mk64.md" in text


@pytest.mark.parametrize(
    "missing, words",
    [
        ({"rom": False}, "the ROM"),
        ({"emulator": False}, "'no-such-mupen64plus' is not on PATH"),
        ({"plugin": False}, "mupen64plus-input-bot"),
    ],
)
def test_mk64_missing_parts_fail_in_one_line(fake_mupen, missing, words):
    fake_mupen(**missing)
    with pytest.raises(KartrlError) as exc:
        make_agent_env("mk64")
    text = _one_line(exc)
    assert words in text and "docs/mk64.md" in text


def test_carracing_without_box2d_names_the_install_command(monkeypatch):
    for name in list(sys.modules):
        if name.startswith("gymnasium.envs.box2d"):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "Box2D", None)
    with pytest.raises(KartrlError) as exc:
        make_agent_env("carracing")
    assert "pip install 'kartrl[carracing]'" in _one_line(exc)


# --- CarRacing -----------------------------------------------------------------------------
def test_carracing_keeps_its_actions_and_time_limit():
    env = make_agent_env("carracing", obs_size=SIZE, env_kwargs={"max_episode_steps": 8})
    assert env.action_space == spaces.Discrete(5)
    _, info = env.reset(seed=0)
    assert not info["finished"] and not info["dnf"] and info["race_time"] == 0
    start_tiles = info["landmark"]  # reset already steps CarRacing once, on the start tiles
    _, _, terminated, truncated, info = env.step(3)
    assert not (terminated or truncated) and info["race_time"] == pytest.approx(4 / 50)
    _, _, terminated, truncated, info = env.step(3)  # 8 CarRacing steps: its TimeLimit
    assert truncated and not terminated and info["dnf"] and not info["finished"]
    assert info["landmark"] >= max(1, start_tiles) and 0 < info["progress"] < 1
    env.close()


def test_carracing_refuses_choices_it_cannot_honour():
    with pytest.raises(KartrlError, match="no track to choose"):
        make_agent_env("carracing", track="raceway")
    with pytest.raises(KartrlError, match="own discrete actions"):
        make_agent_env("carracing", action_set="fine")


# --- gym:<id> ------------------------------------------------------------------------------
def test_gym_id_picks_the_image_of_a_dict_and_drops_alpha():
    import pixel_envs  # noqa: F401  (registers the test envs)

    for name in ("kartrl_test/DictPixels-v0", "kartrl_test/RGBAPixels-v0"):
        env = make_agent_env(f"gym:{name}", obs_size=SIZE, frame_skip=1)
        obs, info = env.reset(seed=0)
        assert obs.shape == SIZE and obs.max() == 255 and set(info) >= RACE_KEYS
        _, _, _, _, info = env.step(1)
        assert info["race_time"] == pytest.approx(1 / 20)


@pytest.mark.parametrize(
    "name, words",
    [
        ("gym:NoSuchEnv-v0", "no Gymnasium env 'NoSuchEnv-v0' is registered"),
        ("gym:CartPol-v1", "did you mean CartPole-v1"),
        ("gym:no_such_module_xyz:Foo-v0", "cannot import module 'no_such_module_xyz'"),
        ("gym:CartPole-v1", "the observation is not an image"),
        ("gym:pixel_envs:kartrl_test/ContinuousPixels-v0", "needs Discrete actions"),
        ("gym:pixel_envs:kartrl_test/TwoCameras-v0", "exactly one image entry"),
        ("gym:", "needs an env id"),
        ("atari", "unknown env 'atari'"),
    ],
)
def test_gym_id_errors_name_the_problem(name, words):
    with pytest.raises(KartrlError) as exc:
        make_agent_env(name)
    assert words in _one_line(exc)


def test_gym_id_pixels_from_render():
    env = make_agent_env(
        "gym:CartPole-v1", obs_size=SIZE, frame_skip=1, env_kwargs={"pixels_from_render": True}
    )
    obs, _ = env.reset(seed=0)
    assert obs.shape == SIZE and env.action_space == spaces.Discrete(2)
    env.close()


# --- arguments -----------------------------------------------------------------------------
def test_make_agent_env_argument_errors():
    with pytest.raises(KartrlError, match="obs_size"):
        make_agent_env("kart", obs_size=(8, 640))
    with pytest.raises(KartrlError, match="unknown action set"):
        make_agent_env("kart", action_set="nope")
    with pytest.raises(KartrlError, match="kart env: .*unexpected keyword"):
        make_agent_env("kart", obs_size=SIZE, env_kwargs={"lapz": 1})
    with pytest.raises(KartrlError, match="frame_skip"):
        make_agent_env("kart", frame_skip=0)


def test_parse_env_kwargs():
    assert parse_env_kwargs(None) == parse_env_kwargs("  ") == {}
    assert parse_env_kwargs("laps=1, start_jitter=TRUE,reward=env,step_cost=0.5,x=none") == {
        "laps": 1,
        "start_jitter": True,
        "reward": "env",
        "step_cost": 0.5,
        "x": None,
    }
    assert parse_env_kwargs("name='a b'") == {"name": "a b"}
    assert parse_env_kwargs('{"render_size": [240, 320], "hud": false}') == {
        "render_size": [240, 320],
        "hud": False,
    }
    for bad, words in [
        ("{laps: 1}", "invalid JSON"),
        ("laps", "is not key=value"),
        ("laps=1,laps=2", "given twice"),
        ("2x=1", "not a valid argument name"),
        ("[1, 2]", "JSON object"),
    ]:
        with pytest.raises(KartrlError, match=words):
            parse_env_kwargs(bad)


def test_kart_kwargs_reach_the_simulator():
    env = make_agent_env("kart", obs_size=SIZE, env_kwargs=parse_env_kwargs("laps=1"))
    assert env.unwrapped.laps == 1
    assert isinstance(env, gym.Env)
