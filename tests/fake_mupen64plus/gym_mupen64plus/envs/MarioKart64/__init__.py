"""Registers Mario-Kart-<Course>-v0 and Mario-Kart-Discrete-<Course>-v0, 1250-step limit."""

from gym.envs.registration import register

COURSES = [
    "Luigi-Raceway", "Moo-Moo-Farm", "Koopa-Troopa-Beach", "Kalimari-Desert",
    "Toads-Turnpike", "Frappe-Snowland", "Choco-Mountain", "Mario-Raceway",
    "Wario-Stadium", "Sherbet-Land", "Royal-Raceway", "Bowsers-Castle",
    "DKs-Jungle-Parkway", "Yoshi-Valley", "Banshee-Boardwalk", "Rainbow-Road",
]  # fmt: skip

for _course in COURSES:
    for _prefix, _entry in (
        ("", "mario_kart_env:MarioKartEnv"),
        ("Discrete-", "discrete_envs:MarioKartDiscreteEnv"),
    ):
        register(
            id=f"Mario-Kart-{_prefix}{_course}-v0",
            entry_point=f"gym_mupen64plus.envs.MarioKart64.{_entry}",
            kwargs={"course": _course.replace("-", "")},
            tags={"mupen": True, "wrapper_config.TimeLimit.max_episode_steps": 1250},
            nondeterministic=True,
        )
