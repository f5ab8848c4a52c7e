"""Mario Kart 64's courses and gym-mupen64plus' env ids for them.

:func:`mk64_course` turns kartrl's track names (``farm``, ``raceway``, ``mountain``) or any
loosely spelt course name into a course; :func:`mk64_env_id` turns that into the env id
gym-mupen64plus registers (``Mario-Kart-<Course>-v0``, or its ``Discrete`` twin).
"""

from __future__ import annotations

import re

from kartrl.errors import KartrlError

COURSES = (
    "Luigi-Raceway",
    "Moo-Moo-Farm",
    "Koopa-Troopa-Beach",
    "Kalimari-Desert",
    "Toads-Turnpike",
    "Frappe-Snowland",
    "Choco-Mountain",
    "Mario-Raceway",
    "Wario-Stadium",
    "Sherbet-Land",
    "Royal-Raceway",
    "Bowsers-Castle",
    "DKs-Jungle-Parkway",
    "Yoshi-Valley",
    "Banshee-Boardwalk",
    "Rainbow-Road",
)
"""The 16 courses, spelt as in gym-mupen64plus' env ids ``Mario-Kart-<Course>-v0``."""

TRACK_COURSES = {"farm": "Moo-Moo-Farm", "raceway": "Luigi-Raceway", "mountain": "Choco-Mountain"}
"""kartrl's track names (the built-in simulator's) and the MK64 courses they are modelled on."""

_ENV_ID = re.compile(r"^Mario-Kart-(Discrete-)?(?P<course>.+)-v\d+$")


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def mk64_course(track: str) -> str:
    """The course for a track name: ``farm``/``raceway``/``mountain`` or any course, loosely
    spelt (``"Moo Moo Farm"``, ``moo-moo-farm``, ``MooMooFarm``).

    Raises:
        KartrlError: an unknown name (the message lists the choices).
    """
    if track in TRACK_COURSES:
        return TRACK_COURSES[track]
    by_key = {_key(c): c for c in COURSES}
    course = by_key.get(_key(track))
    if course is None:
        raise KartrlError(
            f"unknown Mario Kart 64 track {track!r}: choose {', '.join(TRACK_COURSES)}, "
            f"a course ({', '.join(COURSES)}) or an env id like Mario-Kart-Moo-Moo-Farm-v0"
        )
    return course


def mk64_env_id(track: str, discrete: bool = False) -> str:
    """The gym-mupen64plus env id for a track, e.g. ``farm`` → ``Mario-Kart-Moo-Moo-Farm-v0``.

    A full id (``Mario-Kart-…-v0`` or ``Mario-Kart-Discrete-…-v0``) is returned as given;
    ``discrete`` then has no effect. ``discrete=True`` names the ``Discrete(12)`` twin.
    """
    if _ENV_ID.match(track):
        return track
    course = mk64_course(track)
    return f"Mario-Kart-{'Discrete-' if discrete else ''}{course}-v0"
