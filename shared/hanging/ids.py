"""Object ids on the bus: ``<class>_<n>`` for whole objects, ``<whole>_<part class>`` for parts.

A functional part perceived on an object (e.g. the MugSuppByHook region of mug_1) is reported
as its own ObjectMask whose id is derived from its whole, so it is as stable as the whole's
track: ``part_id("mug_1", "MugSuppByHook") == "mug_1_mugsuppbyhook"``.
"""

from __future__ import annotations

import re

_ID = re.compile(r"^[a-z][a-z0-9_]*$")


def snake(class_name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", class_name.lower()).strip("_")


def part_id(whole_id: str, part_class: str) -> str:
    return f"{whole_id}_{snake(part_class)}"


def whole_of(part: str, part_class: str) -> str | None:
    suffix = "_" + snake(part_class)
    return part[: -len(suffix)] if part.endswith(suffix) and len(part) > len(suffix) else None


def valid_object_id(object_id: str) -> bool:
    return bool(_ID.match(object_id))
