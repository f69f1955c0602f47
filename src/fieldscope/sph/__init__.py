"""SPH machinery shared by the SPH renderers and resamplers: kernels, cell grids, importance."""
