"""Integrators: one module per way of walking a ray through a field."""
