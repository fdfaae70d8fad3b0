"""io: what a run writes and reads back: reports, charts, zarr recordings."""
