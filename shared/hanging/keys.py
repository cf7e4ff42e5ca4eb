"""The one place where Zenoh key expressions are built and parsed.

Layout (see docs/keyspace.md for the table of every key)::

    hanging/@v1/<robot>/<service>/<kind>/<subject>[/<qualifier>]   data
    hanging/@v1/<robot>/@alive/<service>/<instance>                liveliness tokens

``@v1`` and ``@alive`` are verbatim chunks: wildcards never cross them, so an old client never
matches new data and ``hanging/@v1/<robot>/**`` never matches liveliness tokens. ``<kind>`` is
``pub`` (stream), ``rpc`` (queryable), ``state`` (latest value) or ``gt`` (simulation ground
truth, read only by training-label generation and evaluation).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .schema import SCHEMA_VERSION

ROOT = "hanging"
VERSION_CHUNK = f"@v{SCHEMA_VERSION}"
ALIVE_CHUNK = "@alive"
KINDS = ("pub", "rpc", "state", "gt")
SERVICES = ("sim", "perception", "reasoning", "part_learning", "pose_solver", "supervisor")

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


class KeyError_(ValueError):
    """A key expression or one of its chunks is not valid in the hanging key space."""


def _check(chunk: str, what: str) -> str:
    if not _NAME.match(chunk):
        raise KeyError_(f"{what} {chunk!r} must be snake_case ([a-z][a-z0-9_]*)")
    return chunk


@dataclass(frozen=True, slots=True)
class DataKey:
    robot: str
    service: str
    kind: str
    subject: str
    qualifier: str = ""


def data_key(robot: str, service: str, kind: str, subject: str, qualifier: str = "") -> str:
    _check(robot, "robot")
    _check(service, "service")
    if kind not in KINDS:
        raise KeyError_(f"kind {kind!r} is not one of {KINDS}")
    _check(subject, "subject")
    parts = [ROOT, VERSION_CHUNK, robot, service, kind, subject]
    if qualifier:
        parts.append(_check(qualifier, "qualifier"))
    return "/".join(parts)


def parse_data_key(key: str) -> DataKey:
    parts = key.split("/")
    if len(parts) not in (6, 7) or parts[0] != ROOT or parts[1] != VERSION_CHUNK:
        raise KeyError_(f"{key!r} is not a {ROOT}/{VERSION_CHUNK} data key")
    if parts[3] == ALIVE_CHUNK:
        raise KeyError_(f"{key!r} is a liveliness key")
    robot, service, kind, subject = parts[2:6]
    qualifier = parts[6] if len(parts) == 7 else ""
    data_key(robot, service, kind, subject, qualifier)  # validates every chunk
    return DataKey(robot, service, kind, subject, qualifier)


def alive_key(robot: str, service: str, instance: str) -> str:
    return "/".join(
        [ROOT, VERSION_CHUNK, _check(robot, "robot"), ALIVE_CHUNK, _check(service, "service"),
         _check(instance, "instance")]
    )


def alive_pattern(robot: str) -> str:
    return "/".join([ROOT, VERSION_CHUNK, _check(robot, "robot"), ALIVE_CHUNK, "*", "*"])


def parse_alive_key(key: str) -> tuple[str, str, str]:
    """Return (robot, service, instance) of a liveliness token key."""
    parts = key.split("/")
    if len(parts) != 6 or parts[:2] != [ROOT, VERSION_CHUNK] or parts[3] != ALIVE_CHUNK:
        raise KeyError_(f"{key!r} is not a liveliness key")
    return parts[2], parts[4], parts[5]


def robot_pattern(robot: str) -> str:
    """Every data key of one robot (never its liveliness tokens)."""
    return "/".join([ROOT, VERSION_CHUNK, _check(robot, "robot"), "**"])


# --- the concrete keys of the system; docs/keyspace.md lists them with their types ---------

def frames(robot: str, camera: str = "head_cam") -> str:
    return data_key(robot, "sim", "pub", "frame", camera)


def ground_truth(robot: str, camera: str = "head_cam") -> str:
    return data_key(robot, "sim", "gt", "frame", camera)


def ground_truth_eval(robot: str) -> str:
    return data_key(robot, "sim", "gt", "eval")


def robot_description(robot: str) -> str:
    return data_key(robot, "sim", "state", "robot")


def sim_action(robot: str) -> str:
    return data_key(robot, "sim", "rpc", "action")


def queries(robot: str) -> str:
    return data_key(robot, "reasoning", "pub", "queries")


def triples(robot: str) -> str:
    return data_key(robot, "perception", "pub", "triples")


def masks(robot: str) -> str:
    return data_key(robot, "perception", "pub", "masks")


def beliefs(robot: str) -> str:
    return data_key(robot, "reasoning", "state", "beliefs")


def goals(robot: str) -> str:
    return data_key(robot, "reasoning", "rpc", "goal")


def why(robot: str) -> str:
    return data_key(robot, "reasoning", "rpc", "why")


def goal_status(robot: str) -> str:
    return data_key(robot, "reasoning", "pub", "goal_status")


def concepts(robot: str) -> str:
    return data_key(robot, "reasoning", "pub", "concepts")


def models(robot: str) -> str:
    return data_key(robot, "part_learning", "pub", "models")


def progress(robot: str, service: str) -> str:
    return data_key(robot, service, "pub", "progress")


def solve(robot: str) -> str:
    return data_key(robot, "pose_solver", "rpc", "solve")


def status(robot: str, service: str, instance: str) -> str:
    return data_key(robot, service, "state", "status", instance)


def status_pattern(robot: str) -> str:
    return "/".join([ROOT, VERSION_CHUNK, _check(robot, "robot"), "*", "state", "status", "*"])
