"""The MJX world: procedural houses, the template model, rendering, perception and events."""
