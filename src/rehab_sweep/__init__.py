"""Parameter sweeps over the batched offline engine: spec, batches, Dask, table, maps."""
