"""A registry of named plugins (objectives, controllers): built-ins, ``register`` calls
and one entry-point group, as nevergrad's registry of classes.

An entry point names an instance or a class (instantiated without arguments) of the
registry's base class. Names are unique: a second plugin under a taken name is refused
with the name of the one that has it (re-registering the same class is allowed, so that
a module may be imported twice).
"""
from __future__ import annotations

from collections.abc import Iterable
from importlib.metadata import entry_points
from typing import Generic, TypeVar

__all__ = ["Registry"]

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(self, kind: str, base: type[T], group: str, builtins: Iterable[T] = ()) -> None:
        self.kind, self.base, self.group = kind, base, group
        self._items: dict[str, T] = {}
        self._loaded = False
        for item in builtins:
            self.register(item)

    def register(self, item: T) -> T:
        """Add ``item`` (an instance of the base class) under its ``name``."""
        name = getattr(item, "name", "")
        if not isinstance(item, self.base) or not name:
            raise ValueError(f"{self.kind} {item!r}: give an instance of "
                             f"{self.base.__qualname__} with a name")
        old = self._items.get(name)
        if old is not None and type(old).__qualname__ != type(item).__qualname__:
            raise ValueError(f"{self.kind} {name!r} is already registered by "
                             f"{type(old).__module__}.{type(old).__qualname__}")
        self._items[name] = item
        return item

    def unregister(self, name: str) -> None:
        """Remove a plugin (tests that add one take it out again)."""
        self._items.pop(name, None)

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for ep in entry_points(group=self.group):
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plugin must say which one it is
                raise ImportError(f"{self.kind} plugin {ep.name} = {ep.value}: {exc}") from exc
            self.register(obj() if isinstance(obj, type) else obj)

    def names(self) -> tuple[str, ...]:
        """Every registered name, the built-ins first."""
        self._load()
        return tuple(self._items)

    def get(self, name: str) -> T:
        """The plugin of that name (``KeyError`` naming the valid ones if unknown)."""
        self._load()
        try:
            return self._items[name]
        except KeyError:
            raise KeyError(f"unknown {self.kind} {name!r}; valid: {list(self._items)}") from None
