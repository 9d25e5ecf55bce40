"""Chapter 5 of the thesis: :mod:`~gpsafe.thesis.ch5.runs` (its plants' setups, runs, claims and
figures) and :mod:`~gpsafe.thesis.ch5.family` (its scenarios as a campaign family, registered when
imported)."""
