"""Solar position (pvlib's SPA) and sun vectors in the plant frame."""

from .position import (Location, as_utc_index, day_times, location_from_site, solar_position,
                       sun_vector_from_angles, sun_vectors)

__all__ = ["Location", "as_utc_index", "day_times", "location_from_site", "solar_position",
           "sun_vector_from_angles", "sun_vectors"]
