"""Parts chosen by kind: a registry per room (the exploration, the actor update), each
entry a config dataclass with a ``kind`` field and the class it builds.

A config names its part as ``{"kind": ..., <that part's own keys>}``: Hydra composes it
from the group ``algo/<room>`` (one option per registered kind, stored from the
dataclass: every key typed, a key another kind owns refused by name), a saved
``config.yaml`` gives it as a plain mapping, Python code as the dataclass itself.
:func:`typed_part` turns any of the three into the dataclass, so a flag that does not
apply to the chosen part cannot be written down.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping


class Registry(dict):
    """``kind -> part class`` for one room (``room``: ``"update"``, ``"exploration"``).
    Each part class has ``kind`` and ``Config`` (a dataclass whose ``kind`` field
    defaults to that kind)."""

    def __init__(self, room: str):
        super().__init__()
        self.room = room

    def register(self, cls):
        """Class decorator: ``@UPDATES.register`` on an :class:`ActorUpdate` subclass.
        Hydra sees it once ``cpgrl.config.register_configs()`` runs (at import, and again
        after a later registration)."""
        kind = cls.kind
        default = dataclasses.fields(cls.Config)
        if not any(f.name == "kind" and f.default == kind for f in default):
            raise TypeError(f"{cls.__name__}.Config needs a field kind: str = {kind!r}")
        if kind in self and self[kind] is not cls:
            raise ValueError(f"algo.{self.room} kind {kind!r} is registered already "
                             f"({self[kind].__module__}.{self[kind].__name__})")  # fmt: skip
        self[kind] = cls
        return cls

    def choices(self) -> str:
        return ", ".join(sorted(self))


def typed_part(key: str, value, registry: Registry, default: str):
    """The config dataclass of the part ``value`` names (None: ``default``'s defaults; a
    string: that kind's defaults).

    Raises:
        ValueError: an unknown kind, a key the chosen kind does not have, or a
            dataclass whose ``kind`` was changed to another part's (naming the group
            override that selects that part instead)."""
    if value is None:
        value = {"kind": default}
    elif isinstance(value, str):  # AlgoConfig(update="natural"): that kind's defaults
        value = {"kind": value}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        kind = value.kind
        cls = registry.get(kind)
        if cls is None:
            raise ValueError(f"{key}.kind must be one of {registry.choices()}; got {kind!r}")
        if not isinstance(value, cls.Config):
            raise ValueError(f"{key}.kind={kind!r} does not match its own keys "
                             f"({type(value).__name__}): choose the part with "
                             f"{key.replace('.', '/')}={kind}")  # fmt: skip
        return value
    if not isinstance(value, Mapping):
        raise ValueError(f"{key} must name a part ({{kind: ...}}), got {value!r}")
    kind = value.get("kind", default)
    if kind not in registry:
        raise ValueError(f"{key}.kind must be one of {registry.choices()}; got {kind!r}")
    config = registry[kind].Config
    own = {f.name for f in dataclasses.fields(config)}
    foreign = sorted(set(value) - own)
    if foreign:
        raise ValueError(f"{key}.{foreign[0]} does not apply to {key}={kind} (its keys: "
                         f"{', '.join(sorted(own - {'kind'}))})")  # fmt: skip
    return config(**dict(value))
