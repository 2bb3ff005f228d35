"""Data: dataset facts, converters, 2D sources, heatmaps and the HDF5 store."""
