"""The dwbench HDF5 store, schema version 1 (``data_specs/store.md``): the one reader and the one writer.

- :mod:`.layout`: the names both agree on (schema, version, chunking) and the validated attribute readers;
- :mod:`.reader`: :func:`open_store` -> :class:`Store` -> :class:`Sequence` (lazy, h5py underneath);
- :mod:`.writer`: :class:`StoreWriter`, crash-safe: one part file per sequence under ``<out>.parts/``, assembled
  into ``<out>.partial`` and renamed onto ``<out>`` only when complete.
"""

from .layout import DENSE_FRAMES_PER_CHUNK, SCHEMA, SCHEMA_VERSION, json_text
from .reader import Sequence, Store, is_store_file, open_store
from .writer import SourceHeatmaps, StoreWriter, environment_fault

__all__ = ["DENSE_FRAMES_PER_CHUNK", "SCHEMA", "SCHEMA_VERSION", "Sequence", "SourceHeatmaps", "Store",
           "StoreWriter", "environment_fault", "is_store_file", "json_text", "open_store"]
