"""Importing this module registers every chapter's scenario family with the campaign engine."""

from gpsafe.thesis.ch3 import family as ch3
from gpsafe.thesis.ch4 import family as ch4
from gpsafe.thesis.ch5 import family as ch5
from gpsafe.thesis.ch6 import family as ch6

#: family name -> family (Chapter 6 first: it also serves the plain names acc, robot and user plants)
FAMILIES = {f.name: f for f in (ch6.FAMILY, ch4.FAMILY, ch5.FAMILY, ch3.FAMILY)}

__all__ = ["FAMILIES"]
