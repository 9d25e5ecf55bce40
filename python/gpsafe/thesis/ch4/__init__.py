"""Chapter 4 of the thesis: :mod:`~gpsafe.thesis.ch4.runs` (its plants' setups, runs, claims and
figures) and :mod:`~gpsafe.thesis.ch4.family` (its scenarios as a campaign family, registered when
imported)."""
