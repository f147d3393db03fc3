"""Name -> factory registries: the one place a configured name becomes an object (robots, devices, ...).

A factory is any callable (a class counts); registering a new kind is one line::

    DEVICES.register("glove", GloveDevice)      # or @DEVICES.register("glove") on the class
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar

from teleskill.errors import ConfigError

T = TypeVar("T")


class Registry(Generic[T]):
    """Factories of one kind of thing, by name.

    Args:
        kind: what the registry makes, for error messages (``"robot"``, ``"device"``, ...).
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._factories: dict[str, Callable[..., T]] = {}

    def register(self, name: str, factory: Callable[..., T] | None = None) -> Any:
        """Register ``factory`` under ``name`` (replacing an earlier one); without ``factory``, a decorator."""
        if factory is None:
            return lambda f: self.register(name, f)
        self._factories[name] = factory
        return factory

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._factories)

    def __contains__(self, name: object) -> bool:
        return name in self._factories

    def make(self, name: str, *args: Any, **kwargs: Any) -> T:
        """Build a ``name`` (its factory called with the arguments given).

        Raises:
            ConfigError: no factory is registered under ``name`` (the message lists those that are).
        """
        if name not in self._factories:
            raise ConfigError(f"unknown {self.kind} {name!r}: use one of {', '.join(self._factories)}")
        return self._factories[name](*args, **kwargs)
