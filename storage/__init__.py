"""Run files (HDF5, format `musclegait-run`): `writer.RunWriter` logs every rollout of an
optimization, `reader.Run` reads it (also while it is written); browse, plots, export and a
PyVista replay work from the file alone. See `storage.schema` for the layout."""
