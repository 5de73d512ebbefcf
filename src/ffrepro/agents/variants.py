"""The variants of §7.2 as three switches (method §7); any other valid combination composes.

=====================  ======  ==========  ====================
name                   shield  Fear Field  adaptive exploration
=====================  ======  ==========  ====================
``q``                  no      no          no
``shielded``           yes     no          no
``fear_field``         yes     yes         no
``adaptive``           yes     yes         yes
``shielded_adaptive``  yes     no          yes    (not the paper's: conf/agent)
=====================  ======  ==========  ====================

The paper's four names only label our numbers (:data:`LABELS`) and set them beside the paper's
(:data:`ffrepro.report.paper.TABLE2`); the report shows the variants in the config's order.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

SWITCHES = ("shield", "fear_field", "adaptive_exploration")
LABELS = {  # the paper's names of its four variants (Table 2)
    "q": "Q-Learning",
    "shielded": "Shielded Q-Learning",
    "fear_field": "+ Fear Field",
    "adaptive": "+ Fear Field + Adaptive exploration",
}


def variant_label(name: str) -> str:
    """The paper's name of a variant (Table 2); a variant of one's own keeps its config name."""
    return LABELS.get(name, name)


@dataclass(frozen=True)
class Variant:
    name: str
    shield: bool
    fear_field: bool
    adaptive_exploration: bool


def is_name(name) -> bool:
    """Whether ``name`` may name a variant or a study's factor: letters, digits, ``_`` and ``-``
    (it names files and MLflow keys: no ``/``, ``..`` or spaces)."""
    return isinstance(name, str) and re.fullmatch(r"[A-Za-z0-9_-]+", name) is not None


def variants_from_config(variants: Mapping) -> list[Variant]:
    """Validated variants from ``agent.variants`` (name -> the three switches)."""
    if not variants:
        raise ValueError(
            "agent.variants is empty: choose agent=all or another option of conf/agent"
        )
    out = []
    for name, switches in variants.items():
        if not is_name(name):
            raise ValueError(f"agent.variants: {name!r} is no name: letters, digits, _ and - "
                             "(a variant's name names files and MLflow keys)")  # fmt: skip
        if not isinstance(switches, Mapping):
            raise ValueError(f"agent.variants.{name}={switches!r}: must be a mapping of the "
                             f"switches {', '.join(SWITCHES)}")  # fmt: skip
        keys = set(switches)
        if keys != set(SWITCHES):
            raise ValueError(
                f"agent.variants.{name}: needs exactly the switches {', '.join(SWITCHES)}"
                f" (got {', '.join(sorted(keys)) or 'none'})"
            )
        for key in SWITCHES:
            if not isinstance(switches[key], bool):
                raise ValueError(
                    f"agent.variants.{name}.{key}={switches[key]!r}: must be true or false"
                )
        if switches["fear_field"] and not switches["shield"]:
            raise ValueError(
                f"agent.variants.{name}: fear_field needs shield (it extends the shield)"
            )
        out.append(Variant(str(name), *(switches[k] for k in SWITCHES)))
    return out
