"""A registry: named entries of one declared interface (a law, a plant), in registration order.

The command line's choices, the campaigns and the tests' parametrizations iterate a registry, so
adding an entry is the only edit a new law or plant needs. `temporarily` adds entries for the
duration of a `with` block, which is how the tests plug in toy ones.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Generic, Protocol, TypeVar


class Named(Protocol):
    @property
    def name(self) -> str: ...


T = TypeVar("T", bound=Named)


class Registry(Generic[T]):
    def __init__(self, kind: str, entries: tuple[T, ...] = ()):
        self.kind = kind
        self._entries: dict[str, T] = {}
        for e in entries:
            self.add(e)

    def add(self, entry: T) -> T:
        if entry.name in self._entries:
            raise ValueError(f"{self.kind} {entry.name!r} registered twice")
        self._entries[entry.name] = entry
        return entry

    def remove(self, name: str) -> None:
        del self._entries[name]

    @contextmanager
    def temporarily(self, *entries: T) -> Iterator[None]:
        """The entries are registered inside the `with` block only."""
        for e in entries:
            self.add(e)
        try:
            yield
        finally:
            for e in entries:
                self._entries.pop(e.name, None)

    def __getitem__(self, name: str) -> T:
        try:
            return self._entries[name]
        except KeyError:
            near = difflib.get_close_matches(name, self._entries, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise KeyError(
                f"unknown {self.kind} {name!r}{hint} (known: {', '.join(self._entries)})"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def values(self) -> tuple[T, ...]:
        return tuple(self._entries.values())

    def items(self) -> tuple[tuple[str, T], ...]:
        return tuple(self._entries.items())
