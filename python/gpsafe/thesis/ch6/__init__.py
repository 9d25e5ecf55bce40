"""Chapter 6 of the thesis: :mod:`~gpsafe.thesis.ch6.runs` (its plants' setups, runs, claims and
figures) and :mod:`~gpsafe.thesis.ch6.family` (its scenarios as a campaign family, registered when
imported)."""
