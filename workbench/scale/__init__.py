"""scale: Dask. Ground truth and method settings farmed out to a cluster."""
