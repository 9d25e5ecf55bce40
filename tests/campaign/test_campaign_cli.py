"""``gpsafe campaign --list`` names every family's scenarios, methods and options; a campaign
without an output folder is refused with a clear message."""

from __future__ import annotations

from gpsafe.campaign.families import get_family, registered_families
from gpsafe.cli import main


def test_list_names_every_scenario_method_and_option(capsys):
    assert main(["campaign", "--list"]) == 0
    out = capsys.readouterr().out
    for name in registered_families():
        fam = get_family(name)  # every registered family is importable
        assert f"{name}: scenarios" in out
        for sc in fam.scenarios:
            assert sc in out
        for m in fam.labels:
            assert m in out
        for k, o in fam.all_options().items():
            assert f"    {k} = {o.default!r}: {o.help}" in out


def test_campaign_needs_an_output_folder(capsys):
    assert main(["campaign", "--scenarios", "acc"]) == 1
    assert "give the output folder OUT" in capsys.readouterr().err
