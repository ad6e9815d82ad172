"""Slicing with CuraEngine: printer profiles, Cura's settings resolved, placement on the bed, estimates."""
