"""Perceptual colour distance (sRGB -> CIELAB, CIEDE2000 ΔE00, the lexicon palette's distances): the
module lives in `text.colour`, where the simulated perception can import it too; re-exported here for the
search factor."""
from ..text.colour import CSS_RGB, WHITE_D65, ciede2000, palette_distance, palette_lab, srgb_to_lab  # noqa: F401
