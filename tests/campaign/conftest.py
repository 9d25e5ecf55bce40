"""The campaign engine's tests run on the thesis's scenario families (registered on import)."""

import gpsafe.thesis.families  # noqa: F401
