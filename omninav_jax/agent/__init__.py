"""OmniNav and the baselines, composed from the three factors (memory, search, interact) over the sim."""
