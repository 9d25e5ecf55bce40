"""The method registry: registration, defaults, clear errors."""

from __future__ import annotations

import pytest

from gpsafe.control.methods import registry


def test_register_make_and_defaults(monkeypatch):
    registry.available()  # the method modules register into the real registry, not the empty one below
    monkeypatch.setattr(registry, "_REGISTRY", {})

    @registry.register("toy-method", "test", "a toy", defaults={"gain": 2.0, "name": "toy"})
    def toy(system, gain, name):
        return (system, gain, name)

    assert registry.make("toy-method", "sys") == ("sys", 2.0, "toy")
    assert registry.make("toy-method", "sys", gain=5.0) == ("sys", 5.0, "toy")
    assert registry.available()["toy-method"].chapter == "test"
    with pytest.raises(KeyError, match="did you mean toy-method"):
        registry.make("toy-methd", "sys")
    with pytest.raises(ValueError, match="already registered"):
        registry.register("toy-method", "test", "again")(lambda: None)
    with pytest.raises(ValueError, match="lower-case"):
        registry.register("Toy", "test", "bad")
