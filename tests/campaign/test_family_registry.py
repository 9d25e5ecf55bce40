"""Scenario families are registered by the module defining them; the engine names none, and a
family reaches a Dask worker by reference (its module is imported there, which registers it)."""

from __future__ import annotations

import pickle
import subprocess
import sys

import pytest

from gpsafe.campaign import registered_families
from gpsafe.campaign.families import family_name, get_family, register_family
from gpsafe.thesis.ch5 import family as ch5


def test_a_family_travels_by_reference_and_registers_where_it_lands():
    blob = pickle.dumps(ch5.FAMILY)
    assert pickle.loads(blob) is ch5.FAMILY
    code = (
        "import pickle, sys\n"
        "from gpsafe.campaign import registered_families as r\n"
        "assert set(r()) == {'scenario'}, r()\n"  # a fresh process knows the library's own family only
        "fam = pickle.loads(sys.stdin.buffer.read())\n"
        "print(fam.name, sorted(r()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], input=blob, capture_output=True, check=True)
    assert out.stdout.decode().split() == ["ch5", "['ch5',", "'scenario']"]


def test_unknown_and_clashing_families_are_refused():
    assert "ch5" in registered_families()
    with pytest.raises(ValueError, match=r"unknown scenario family 'nope'; registered: .*ch5"):
        get_family("nope")
    assert family_name("ch5-acc") == "ch5"

    class Other(type(ch5.FAMILY)):  # another class under a taken name
        pass

    with pytest.raises(ValueError, match="already registered"):
        register_family(Other())
    with pytest.raises(ValueError, match="needs a name"):
        register_family(object())  # type: ignore[arg-type]
