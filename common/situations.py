"""The set plays a campaign can study, and where on the pitch each may be staged.

Every place is given in the attackers' frame: they attack the goal at x = +52.5, the
pitch is |x| <= 52.5, |y| <= 34 (rcssserver's). A pairing of a situation other than the
corner kick is keyed `situation:cluster`, so that one opponent sits in one cluster per
situation and corner-only campaigns, databases and clusters files keep their bare names.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

Spot = tuple[float, float]

HALF_LENGTH = 52.5
HALF_WIDTH = 34.0
PENALTY_AREA_X = HALF_LENGTH - 16.5
PENALTY_AREA_HALF_WIDTH = 20.16
GOAL_AREA_X = HALF_LENGTH - 5.5
GOAL_AREA_HALF_WIDTH = 9.16
KEY_SEPARATOR = ":"


class Situation(StrEnum):
    """A set play of ours, staged by the trainer with the play mode of its name."""

    CORNER_KICK = "corner_kick"
    FREE_KICK = "free_kick"
    """A direct free kick: a goal may be scored from the kick itself."""
    INDIRECT_FREE_KICK = "indirect_free_kick"
    KICK_IN = "kick_in"


@dataclass(frozen=True)
class SituationKind:
    """What a situation is to a helios-base team and to the judge."""

    our_role: str
    """The helios-base formation file our team reads for it (Strategy::getFormation)."""
    their_role: str
    """The file the defending team reads for it."""
    default_spots: tuple[Spot, ...]
    """Where it is staged when the campaign gives no spots (none: the referee's corners)."""
    outcomes: tuple[str, ...] = ()
    """Outcomes judged for it beyond every set play's own."""

    def role(self, ours: bool) -> str:
        return self.our_role if ours else self.their_role


KINDS: dict[Situation, SituationKind] = {
    Situation.CORNER_KICK: SituationKind(
        "kickin-our-formation.conf", "setplay-opp-formation.conf", ()
    ),
    Situation.FREE_KICK: SituationKind(
        "setplay-our-formation.conf",
        "setplay-opp-formation.conf",
        ((27.5, 0.0), (30.0, 14.0)),  # 25 m from goal, central; about 26 m, wide
    ),
    Situation.INDIRECT_FREE_KICK: SituationKind(
        "indirect-freekick-our-formation.conf",
        "indirect-freekick-opp-formation.conf",
        ((34.0, 0.0),),  # just outside the penalty area
    ),
    Situation.KICK_IN: SituationKind(
        "kickin-our-formation.conf",
        "setplay-opp-formation.conf",
        ((36.0, 34.0), (30.0, -34.0)),  # the attacking third, both touchlines
        ("box_possession",),
    ),
}
SITUATIONS = tuple(s.value for s in Situation)


PLURALS = {
    Situation.CORNER_KICK: "corner kicks",
    Situation.FREE_KICK: "free kicks",
    Situation.INDIRECT_FREE_KICK: "indirect free kicks",
    Situation.KICK_IN: "kick-ins",
}
"""What a person calls several of them (a log line, an error)."""


def one(situation: Situation) -> str:
    """What a person calls one of them: corner kick, free kick, kick-in."""
    return PLURALS[situation].removesuffix("s")


def spot_problem(situation: Situation, spot: Spot) -> str | None:
    """Why `spot` is no place to stage `situation` (attackers' frame), or None."""
    x, y = spot
    if situation == Situation.CORNER_KICK:
        return "corner kicks are staged where the referee puts them; give no spots"
    if not (abs(x) <= HALF_LENGTH and abs(y) <= HALF_WIDTH):
        return f"({x:g}, {y:g}) is off the pitch (|x| <= {HALF_LENGTH}, |y| <= {HALF_WIDTH:g})"
    if x <= 0.0:
        return f"({x:g}, {y:g}) is in our own half; set plays are studied in the attacking one"
    in_penalty = x >= PENALTY_AREA_X and abs(y) <= PENALTY_AREA_HALF_WIDTH
    if situation == Situation.FREE_KICK and in_penalty:
        return f"({x:g}, {y:g}) is inside the penalty area, where a foul gives a penalty kick"
    in_goal_area = x >= GOAL_AREA_X and abs(y) <= GOAL_AREA_HALF_WIDTH
    if situation == Situation.INDIRECT_FREE_KICK and in_goal_area:
        return f"({x:g}, {y:g}) is inside the goal area"
    if situation == Situation.KICK_IN and abs(y) != HALF_WIDTH:
        return f"({x:g}, {y:g}) is not on a touchline: a kick-in is taken at y = +-{HALF_WIDTH:g}"
    return None


def pairing_cluster(situation: Situation | str, cluster: str) -> str:
    """The key of `cluster` for `situation`: the bare name for corner kicks."""
    if situation == Situation.CORNER_KICK:
        return cluster
    return f"{situation}{KEY_SEPARATOR}{cluster}"


def split_key(key: str) -> tuple[Situation, str]:
    """(situation, cluster name) of a pairing's cluster key."""
    head, sep, tail = key.partition(KEY_SEPARATOR)
    if sep and head in SITUATIONS:
        return Situation(head), tail
    return Situation.CORNER_KICK, key
