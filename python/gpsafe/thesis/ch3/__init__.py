"""Chapter 3 of the thesis: :mod:`~gpsafe.thesis.ch3.runs` (its plants' setups, runs, claims and
figures) and :mod:`~gpsafe.thesis.ch3.family` (its scenarios as a campaign family, registered when
imported)."""
