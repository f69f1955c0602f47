"""Resampling fields to points and regular grids (SPH → grid, Voronoi → grid)."""
