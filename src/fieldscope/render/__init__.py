"""Rendering: camera, transfer function, film and the integrators that walk rays through fields."""
